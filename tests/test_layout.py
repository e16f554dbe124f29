"""Package layout rules (docs/architecture.md#packages)."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import agvsim.control
import agvsim.perception

from .conftest import REPO


def _modules(package) -> list[str]:
    return [m.name for m in pkgutil.walk_packages(package.__path__, package.__name__ + ".")]


# Run in a fresh interpreter where MuJoCo and Gymnasium cannot be imported (as in a venv without
# them): every on-board module must import, and nothing of the simulator may come with it.
_WITHOUT_SIMULATOR = """
import importlib, importlib.abc, sys
BLOCKED = ("mujoco", "gymnasium")
class Blocker(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None
sys.meta_path.insert(0, Blocker())
for m in MODULES:
    importlib.import_module(m)
on_board = ("agvsim.perception", "agvsim.control")
bad = [m for m in sys.modules if m.split(".")[0] in BLOCKED
       or (m.startswith("agvsim.") and not m.startswith(on_board))]
print(bad)
sys.exit(1 if bad else 0)
"""


def test_perception_and_control_import_without_the_simulator():
    modules = [agvsim.perception.__name__, agvsim.control.__name__]
    modules += _modules(agvsim.perception) + _modules(agvsim.control)
    assert len(modules) > 3
    code = f"MODULES = {modules!r}\n" + _WITHOUT_SIMULATOR
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_python_control_is_not_shadowed():
    import control

    assert hasattr(control, "tf"), "the import name 'control' must be python-control"


def _agvsim_import_graph() -> dict[str, set[str]]:
    """Module → the agvsim modules it imports anywhere (top level, in functions, for typing)."""
    import ast
    from pathlib import Path

    import agvsim

    root = Path(agvsim.__file__).parent
    files = {}
    for p in root.rglob("*.py"):
        parts = p.relative_to(root.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        files[name] = p
    graph = {}
    for name, p in files.items():
        deps = set()
        tree = ast.parse(p.read_text(encoding="utf-8"))
        # Imports for type checkers only (``if TYPE_CHECKING:``) load nothing: no edge.
        for node in ast.walk(tree):
            if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
                node.body = []
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                deps.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                deps.add(node.module)
                deps.update(f"{node.module}.{a.name}" for a in node.names)
        # Every module imports the package itself on the way: that edge is no circle.
        graph[name] = {d for d in deps if d in files and d not in (name, "agvsim")}
    return graph


def test_agvsim_modules_import_each_other_without_a_circle():
    graph = _agvsim_import_graph()
    # The graph sees imports inside functions.
    assert "agvsim.tools.runner" in graph["agvsim.commands"]
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for d in sorted(graph[m]):
            assert state.get(d) != 1, "import circle: " + " -> ".join([*path, m, d])
            if d not in state:
                visit(d, [*path, m])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])


def test_observers_and_envs_read_no_loop_internals():
    """Rerun, the video, the bag and the envs see the run through Tick and RunInfo only."""
    import ast
    from pathlib import Path

    import agvsim

    internals = {"sim", "sensor", "navigator", "stats", "plant", "onboard", "perception"}
    root = Path(agvsim.__file__).parent
    envs = tuple(
        f"envs/{m}.py" for m in ("corridor", "common", "corridor_task", "gain_tuning", "vector")
    )
    for module in ("viz/rerun.py", "viz/video.py", "viz/rosbag.py", *envs):
        tree = ast.parse((root / module).read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr in internals:
                owner = node.value
                name = owner.id if isinstance(owner, ast.Name) else getattr(owner, "attr", "")
                assert name != "loop", f"{module}:{node.lineno} reads loop.{node.attr}"


def test_every_script_imports():
    """The scripts in scripts/ follow the package's moves (they import it at the top)."""
    import importlib.util

    scripts = sorted((REPO / "scripts").glob("*.py"))
    assert scripts
    for path in scripts:
        spec = importlib.util.spec_from_file_location(f"script_{path.stem}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)  # main() runs only under __main__
        assert callable(module.main), path.name
