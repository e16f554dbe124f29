#!/usr/bin/env bash
# Tuning the gains: sweep, tune, run (docs/sweeps.md). Runs from any directory: a bare
# scenario name finds the shipped scenarios/paper_corridor.yaml; results go to ./runs/.
# The defaults are the docs' (and the README's); a quick try:
#   K1=2:10:2 K2=4,12 SEEDS=1 TRIALS=3 DURATION=6 bash examples/tuning.sh
# (tune's default metric scores each run after its first 5 s: DURATION must exceed 5)
set -euo pipefail
K1=${K1:-2:10:5} K2=${K2:-4,8,12,16} SEEDS=${SEEDS:-2} TRIALS=${TRIALS:-40}
SHORT=()
if [ -n "${DURATION:-}" ]; then SHORT=(--set "duration_s=$DURATION"); fi

# 1. A K1 x K2 grid on the paper corridor, 2 local workers, 2 seeds per point (analytic sensor).
agvsim sweep paper_corridor.yaml --grid "control.K1=$K1" --grid "control.K2=$K2" \
    --seeds "$SEEDS" --workers 2 --out runs/sweep "${SHORT[@]}"

# 2. Let Optuna (TPE) search the same gains; the study is runs/tune/study.journal.
agvsim tune paper_corridor.yaml --trials "$TRIALS" --workers 2 \
    --param control.K1=0:20 --param control.K2=0:40 --out runs/tune "${SHORT[@]}"

# 3. Run the best gains with the rendered camera.
agvsim run paper_corridor.yaml --set control.K1=14.2 --set control.K2=26.55 --rerun save \
    --out runs/best "${SHORT[@]}"
