"""Package layout rules (DESIGN §3)."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import agvsim.control
import agvsim.perception


def _modules(package) -> list[str]:
    return [m.name for m in pkgutil.walk_packages(package.__path__, package.__name__ + ".")]


def test_perception_and_control_never_import_mujoco():
    modules = [agvsim.perception.__name__, agvsim.control.__name__]
    modules += _modules(agvsim.perception) + _modules(agvsim.control)
    assert len(modules) > 3
    code = (
        "import importlib, sys\n"
        f"for m in {modules!r}: importlib.import_module(m)\n"
        "bad = [m for m in sys.modules if m == 'mujoco' or m.startswith('mujoco.')]\n"
        "print(bad)\n"
        "sys.exit(1 if bad else 0)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_python_control_is_not_shadowed():
    import control

    assert hasattr(control, "tf"), "the import name 'control' must be python-control"
