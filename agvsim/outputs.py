"""Output directories that appear whole or not at all."""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

from agvsim.errors import InputError


@contextlib.contextmanager
def atomic_output_dir(out: str | Path, marker_files: tuple[str, ...]) -> Iterator[Path]:
    """Yields a temporary directory that replaces ``out`` when the block completes.

    If the block raises, ``out`` is left as it was and the temporary directory is removed. An
    existing non-empty ``out`` is replaced only when it holds one of ``marker_files`` (it is then
    an earlier agvsim output); anything else is refused with an :class:`InputError`.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(str(out), "--out", "exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not any((out / f).exists() for f in marker_files):
        raise InputError(
            str(out),
            "--out",
            "is a non-empty directory that is not agvsim output; not replacing it",
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        yield tmp
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
