"""``agvsim sweep --backend ray --address`` against a real two-node cluster on 127.0.0.1.

The head is started with ``ray start --head --block`` and a second node joins it as a process of
its own (one CPU each, no dashboard, a temp dir of the test's own), so that each node belongs to
a process this test owns: ending its process group stops the node. ``ray stop`` is not used: it
stops every Ray process on the machine, other users' clusters included.

Everything stays on the loopback interface. On Linux Ray swaps 127.0.0.1 for the machine's
routable address (``resolve_ip_for_localhost``) and listens on it, unless
``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, which keeps every server and address on 127.0.0.1. With
that setting ``ray start --address`` refuses to join, so the second node is started through Ray's
own node API (as ``ray.cluster_utils.Cluster`` does), and every driver (the sweep, the checks)
runs in a subprocess with the same environment.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from agvsim.tools.sweep import TIMING_METRICS, read_results, run_sweep

from .conftest import SCENARIOS, ray_home

pytestmark = pytest.mark.slow  # two Ray nodes start in ~15 s, then two small sweeps

SCENARIO = str(SCENARIOS / "paper_corridor.yaml")
GRID = ["control.K1=3,6", "control.K2=5,10"]
SHORT = "duration_s=3"
RAY = Path(sys.executable).with_name("ray")
# Loopback only (see the module docstring), no usage statistics; HOME: see conftest.ray_home.
RAY_ENV = {**os.environ, "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0"}

# The second node: Ray's node API (``ray start --address`` refuses while clusters are disabled).
SECOND_NODE = """
import signal, sys, time
from ray._private.node import Node
from ray._private.parameter import RayParams
params = RayParams(gcs_address=sys.argv[1], node_ip_address="127.0.0.1", num_cpus=1,
                   temp_dir=sys.argv[2], min_worker_port=0, max_worker_port=0)
node = Node(params, head=False, shutdown_at_exit=True, spawn_reaper=True)
print("Ray runtime started", flush=True)
stop = []
signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
while not stop:
    time.sleep(0.2)
node.kill_all_processes(check_alive=False, allow_graceful=True)
"""

# A driver that reports the cluster's live nodes and their addresses, and its CPUs.
CLUSTER_STATE = """
import json, sys, time, ray
ray.init(address=sys.argv[1], log_to_driver=False)
want = int(sys.argv[2])
deadline = time.monotonic() + 30
while time.monotonic() < deadline:
    alive = [n["NodeManagerAddress"] for n in ray.nodes() if n["Alive"]]
    free = ray.available_resources().get("CPU", 0)
    if len(alive) >= want and free >= want:
        break
    time.sleep(0.2)
print(json.dumps({"alive": alive, "cpus": ray.cluster_resources().get("CPU"), "free": free}))
ray.shutdown()
"""


def _cluster_state(address: str, want: int = 2) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", CLUSTER_STATE, address, str(want)],
        env=RAY_ENV,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_started(proc: subprocess.Popen, log: Path, timeout_s: float = 120.0) -> None:
    """Waits until ``ray start --block`` says its node runs (its log), or fails with the log."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        text = log.read_text(errors="replace") if log.exists() else ""
        if "Ray runtime started" in text:
            return
        if proc.poll() is not None:
            pytest.fail(f"ray start exited with {proc.returncode}:\n{text[-3000:]}")
        time.sleep(0.2)
    pytest.fail(f"ray start did not come up in {timeout_s:.0f} s:\n{text[-3000:]}")


def _stop(nodes: list[subprocess.Popen]) -> None:
    """SIGTERM to each ``ray start --block`` (it stops its node), then SIGKILL what is left."""
    for proc in reversed(nodes):  # the second node before the head
        if proc.poll() is None:
            proc.terminate()
    for proc in reversed(nodes):
        try:
            proc.wait(timeout=45)
        except subprocess.TimeoutExpired:
            pass
        try:  # the node's processes share its process group (start_new_session below)
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()


@pytest.fixture(scope="module")
def ray_cluster():
    """The address (127.0.0.1:PORT) of a running head plus one more node, each with one CPU."""
    pytest.importorskip("ray")
    if not RAY.exists():
        pytest.skip(f"no ray CLI beside {sys.executable}")
    # A short root: Ray's unix sockets live under it (108-byte limit on a socket path).
    root = Path(tempfile.mkdtemp(prefix="agvray", dir="/tmp"))
    address = f"127.0.0.1:{_free_port()}"
    RAY_ENV["HOME"] = str(ray_home(root / "home"))
    # Ray's token authentication: one token of this cluster's own, in that HOME, for every node
    # and driver.
    subprocess.run(
        [str(RAY), "get-auth-token", "--generate"],
        env=RAY_ENV,
        check=True,
        capture_output=True,
        timeout=60,
    )
    nodes: list[subprocess.Popen] = []

    def start(name: str, cmd: list[str]) -> None:
        log = root / f"{name}.log"
        with open(log, "w") as f:
            nodes.append(
                subprocess.Popen(
                    cmd, stdout=f, stderr=subprocess.STDOUT, env=RAY_ENV, start_new_session=True
                )
            )
        _wait_started(nodes[-1], log)

    try:
        start(
            "head",
            [
                str(RAY),
                "start",
                "--block",
                "--head",
                "--port",
                address.rpartition(":")[2],
                "--num-cpus",
                "1",
                "--node-ip-address",
                "127.0.0.1",
                "--temp-dir",
                str(root / "head"),
                "--include-dashboard=false",
                "--disable-usage-stats",
            ],
        )
        start("node2", [sys.executable, "-c", SECOND_NODE, address, str(root / "node2")])
        # A short-lived driver checks the cluster really has both nodes, on loopback.
        state = _cluster_state(address)
        assert len(state["alive"]) == 2 and state["cpus"] == 2, state
        assert set(state["alive"]) == {"127.0.0.1"}, state
        yield address
    finally:
        _stop(nodes)
        shutil.rmtree(root, ignore_errors=True)


def _comparable(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_METRICS} for r in rows]


def test_a_sweep_on_a_two_node_cluster_gives_the_local_pool_s_metrics(ray_cluster, tmp_path):
    out = tmp_path / "cluster"
    cmd = [
        sys.executable,
        "-m",
        "agvsim",
        "sweep",
        SCENARIO,
        "--grid",
        GRID[0],
        "--grid",
        GRID[1],
        "--set",
        SHORT,
        "--backend",
        "ray",
        "--address",
        ray_cluster,
        "--out",
        str(out),
    ]
    done = subprocess.run(cmd, env=RAY_ENV, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    run_sweep(SCENARIO, GRID, tmp_path / "local", overrides=[SHORT], workers=2, progress=False)
    on_cluster = read_results(out / "results.csv")
    assert len(on_cluster) == 4 and all(r["status"] == "ok" for r in on_cluster)
    assert _comparable(on_cluster) == _comparable(read_results(tmp_path / "local" / "results.csv"))


def test_ctrl_c_on_a_cluster_sweep_cancels_its_tasks_and_keeps_what_finished(ray_cluster, tmp_path):
    out = tmp_path / "interrupted"
    cmd = [
        sys.executable,
        "-m",
        "agvsim",
        "sweep",
        SCENARIO,
        "--grid",
        "control.K1=2:8:4",
        "--set",
        "duration_s=40",
        "--backend",
        "ray",
        "--address",
        ray_cluster,
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=RAY_ENV,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and not read_results(out / "results.csv"):
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.1)
        seen = read_results(out / "results.csv")
        assert seen, "no run finished in time"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)  # a bound, not a timing assertion
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 130, err
    kept = read_results(out / "results.csv")
    assert len(seen) <= len(kept) < 4
    assert f"{len(kept)} of 4 runs kept" in err
    # The cluster is free again: no task of the interrupted sweep holds a CPU.
    assert _cluster_state(ray_cluster)["free"] == 2


def _raylet_of(proc: subprocess.Popen) -> int:
    """The pid of the raylet that a node process (``SECOND_NODE``) started."""
    import psutil

    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        for child in psutil.Process(proc.pid).children(recursive=True):
            try:
                if child.name() == "raylet" or "raylet" in " ".join(child.cmdline()[:1]):
                    return child.pid
            except psutil.NoSuchProcess:
                continue
        time.sleep(0.2)
    pytest.fail("the node started no raylet")


def _busy(proc: subprocess.Popen) -> bool:
    """Whether a worker of the node runs one of the sweep's tasks (its process title says so)."""
    import psutil

    for child in psutil.Process(proc.pid).children(recursive=True):
        try:
            if "_with_kept_renderers" in " ".join(child.cmdline()):
                return True
        except psutil.NoSuchProcess:
            continue
    return False


def _kill_a_third_node_mid_run(address: str, cmd: list[str], progress) -> str:
    """Runs ``cmd`` on the cluster plus a third node and kills that node's raylet mid-run.

    The raylet dies (kill -9) once ``progress()`` is true and the node runs one of the tasks;
    returns the command's stderr after checking that it succeeded.
    """
    root = Path(tempfile.mkdtemp(prefix="agvn3", dir="/tmp"))
    log = root / "node3.log"
    with open(log, "w") as f:
        node = subprocess.Popen(
            [sys.executable, "-c", SECOND_NODE, address, str(root / "n")],
            stdout=f,
            stderr=subprocess.STDOUT,
            env=RAY_ENV,
            start_new_session=True,
        )
    try:
        _wait_started(node, log)
        # Three or more: a node killed by an earlier test may not be declared dead yet.
        assert len(_cluster_state(address, want=3)["alive"]) >= 3
        raylet = _raylet_of(node)
        proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=RAY_ENV
        )
        deadline = time.monotonic() + 300
        busy = False  # looked at once a round: a short run may end between two looks
        while time.monotonic() < deadline:
            busy = progress() and _busy(node)
            if busy:
                break
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.1)
        assert busy, "the third node never ran a run"
        os.kill(raylet, signal.SIGKILL)  # the node is lost with the run it was doing
        _, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err
        return err
    finally:
        try:
            os.killpg(node.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        node.wait()
        shutil.rmtree(root, ignore_errors=True)


def test_a_node_killed_mid_sweep_loses_nothing_and_counts_nothing_twice(ray_cluster, tmp_path):
    # A third node joins the cluster; once the sweep's runs are going on all three, kill -9 of
    # its raylet loses that node. Ray retries its task on the two that remain (max_retries).
    grid = ["control.K1=2:8:6"]
    long = "duration_s=40"
    out = tmp_path / "lost_node"
    cmd = [
        sys.executable,
        "-m",
        "agvsim",
        "sweep",
        SCENARIO,
        "--grid",
        grid[0],
        "--set",
        long,
        "--backend",
        "ray",
        "--address",
        ray_cluster,
        "--out",
        str(out),
    ]
    _kill_a_third_node_mid_run(ray_cluster, cmd, lambda: bool(read_results(out / "results.csv")))
    rows = read_results(out / "results.csv")
    assert [(r["point"], r["seed"]) for r in rows] == [(str(p), "7") for p in range(6)]
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    run_sweep(SCENARIO, grid, tmp_path / "local", overrides=[long], workers=2, progress=False)
    assert _comparable(rows) == _comparable(read_results(tmp_path / "local" / "results.csv"))


def test_a_node_killed_mid_tune_fails_no_trial_and_runs_every_one(ray_cluster, tmp_path):
    optuna = pytest.importorskip("optuna")
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    from agvsim.tools.tune_recovery import FlockLock

    out = tmp_path / "tune"
    journal = str(out / "study.journal")
    cmd = [
        sys.executable,
        "-m",
        "agvsim",
        "tune",
        SCENARIO,
        "--trials",
        "6",
        "--workers",
        "3",
        "--set",
        "duration_s=40",
        "--backend",
        "ray",
        "--address",
        ray_cluster,
        "--out",
        str(out),
    ]

    def trials():
        storage = JournalStorage(JournalFileBackend(journal, lock_obj=FlockLock(journal)))
        return optuna.load_study(study_name="agvsim-paper_corridor", storage=storage).trials

    def running() -> bool:
        try:
            return any(t.state.name == "RUNNING" for t in trials())
        except Exception:  # not created yet
            return False

    _kill_a_third_node_mid_run(ray_cluster, cmd, running)
    states = [t.state.name for t in trials()]
    assert states == ["COMPLETE"] * 6, states
    assert json.loads((out / "best.json").read_text())["complete"] == 6
