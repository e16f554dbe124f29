"""The CI gates: `.ci/run` lints before it tests, and `make lint` fails on each kind of error."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import REPO

BIN = Path(sys.executable).parent
DOC = '"""A module."""\n\n'  # the package's docstring rule wants one
CLEAN = DOC + "x = 1\n"
# Each file passes the gates before its own, and what the failing tool says.
BROKEN = {
    "lint": (DOC + "import os\n\nx = 1\n", "F401"),  # os imported and unused
    "format": (DOC + "x=1\n", "would be reformatted"),  # ruff format would write `x = 1`
    "type": (DOC + 'x: int = "one"\n', "Incompatible types"),  # a str assigned to an int
}


def test_ci_runs_the_lint_gates_and_builds_the_docs_before_the_tests():
    lines = [ln.strip() for ln in (REPO / ".ci" / "run").read_text().splitlines()]
    assert "set -euo pipefail" in lines  # a failing `make lint` or `make docs` stops the script
    assert lines.index("make lint") < lines.index("make docs") < lines.index("make test")


def _lint(path: Path, tmp: Path) -> subprocess.CompletedProcess:
    """`make lint` on one file: ruff and mypy from this interpreter's environment, without
    setting that environment up again (`-o setup-dev`)."""
    args = [f"VENV={BIN.parent}", f"LINT_PATHS={path}", f"MYPY_PATHS={path}"]
    caches = {"MYPY_CACHE_DIR": str(tmp / "mypy"), "RUFF_CACHE_DIR": str(tmp / "ruff")}
    return subprocess.run(
        ["make", "-s", "-o", "setup-dev", "lint", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        env={"PATH": f"{BIN}:/usr/bin:/bin", **caches},
    )


@pytest.mark.skipif(
    shutil.which("make") is None or not (BIN / "ruff").exists() or not (BIN / "mypy").exists(),
    reason="needs make and the dev extra (ruff, mypy)",
)
@pytest.mark.parametrize("kind", ["lint", "format", "type"])
def test_make_lint_fails_on_a_lint_format_or_type_error(tmp_path, kind):
    good = tmp_path / "good.py"
    good.write_text(CLEAN)
    passed = _lint(good, tmp_path)
    assert passed.returncode == 0, passed.stdout + passed.stderr
    bad = tmp_path / "bad.py"
    text, message = BROKEN[kind]
    bad.write_text(text)
    failed = _lint(bad, tmp_path)
    assert failed.returncode != 0, failed.stdout + failed.stderr
    assert message in failed.stdout + failed.stderr
