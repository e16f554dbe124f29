#!/usr/bin/env bash
# The RL baseline (docs/rl.md; extra `rl`): train PPO on Corridor-v0, then
# compare the policy with the PID on the same scenarios and seeds. Results go to ./runs/rl/.
# The defaults are the docs'; a quick try: TIMESTEPS=256 SEEDS=1 bash examples/rl_baseline.sh
set -euo pipefail
TIMESTEPS=${TIMESTEPS:-200000} SEEDS=${SEEDS:-3}

python -m agvsim.tools.rl train --algo ppo --timesteps "$TIMESTEPS" --envs 2 --out runs/rl
python -m agvsim.tools.rl evaluate --model runs/rl/ppo_corridor.zip --seeds "$SEEDS" --out runs/rl
