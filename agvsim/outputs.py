"""Output directories: one rule for every command, and directories that appear whole or not at all.

The rule (:func:`check_output_dir`): ``--out`` may be missing, empty, or a directory that an
earlier run of the same command wrote (it holds one of that command's marker files); a file, a
non-empty directory of anything else, or a path that cannot be created is refused as bad input
before any work starts. :func:`atomic_output_dir` applies the rule again and writes through a
temporary directory that replaces ``--out`` only once complete.
"""

from __future__ import annotations

import contextlib
import glob
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

from agvsim.errors import InputError


def _os_reason(e: OSError) -> str:
    return e.strerror or type(e).__name__


def check_output_dir(out: str | Path, marker_files: tuple[str, ...], command: str) -> bool:
    """Checks that ``command`` may write ``out`` and creates its parent directories.

    Args:
        out: the output directory.
        marker_files: files whose presence marks earlier output of ``command``.
        command: the command's name, for the message (``run``, ``sweep``...).

    Returns:
        True when ``out`` holds earlier output of the command (it will be replaced, or resumed by
        ``sweep`` and ``tune``), False when it is missing or empty.

    Raises:
        InputError: naming ``out`` and ``--out``: a file, a non-empty directory that is not
            earlier output of the command, or a path whose parent cannot be created.
    """
    out = Path(out)
    try:
        if out.exists() and not out.is_dir():
            raise InputError(str(out), "--out", "exists and is not a directory")
        earlier = out.is_dir() and any(out.iterdir())
    except OSError as e:
        raise InputError(str(out), "--out", f"cannot be read: {_os_reason(e)}") from None
    if earlier and not any((out / f).exists() for f in marker_files):
        raise InputError(
            str(out),
            "--out",
            f"is a non-empty directory that is not earlier 'agvsim {command}' output "
            f"(no {' or '.join(marker_files)}); not writing into it",
        )
    _refuse_a_file_above(out)
    # Create the parents and a directory beside ``out``: the surest test that it can be written.
    probe = out.parent / f".{out.name}.probe-{os.getpid()}"
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        probe.mkdir()
        probe.rmdir()
    except OSError as e:
        raise InputError(str(out), "--out", f"cannot be created: {_os_reason(e)}") from None
    return earlier


def _refuse_a_file_above(path: Path) -> None:
    """Raises :class:`InputError` when the nearest existing parent of ``path`` is not a folder."""
    for parent in path.parents:
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                raise InputError(str(path), "--out", f"cannot be created: {parent} is a file")
            return


def replaced_note(replaced: bool) -> str:
    """What a command appends to its output path when it replaced earlier output."""
    return " (replaced the earlier output)" if replaced else ""


def process_gone(pid: int) -> bool:
    """True when no live process has ``pid`` (a zombie counts as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except (OSError, IndexError):
        return False


def remove_stale_partials(path: Path) -> None:
    """Removes ``.<name>.partial-PID`` (and ``.probe-PID``) beside ``path`` whose process is gone.

    A command writes through them and removes them when it ends, even on Ctrl-C or SIGTERM; only
    kill -9 or a lost machine leaves them behind.
    """
    try:
        siblings = list(path.parent.glob(f".{glob.escape(path.name)}.*-*"))
    except OSError:
        return
    for p in siblings:
        kind, _, pid = p.name[len(path.name) + 2 :].rpartition("-")
        if kind not in ("partial", "probe") or not pid.isdigit() or not process_gone(int(pid)):
            continue
        with contextlib.suppress(OSError):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()


@contextlib.contextmanager
def atomic_output_dir(
    out: str | Path, marker_files: tuple[str, ...], command: str = "run"
) -> Iterator[Path]:
    """Yields a temporary directory that replaces ``out`` when the block completes.

    ``out`` is checked by :func:`check_output_dir` first. If the block raises, ``out`` is left
    as it was and the temporary directory is removed.
    """
    out = Path(out)
    check_output_dir(out, marker_files, command)
    remove_stale_partials(out)
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
    try:
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir()
    except OSError as e:
        raise InputError(str(out), "--out", f"cannot be created: {_os_reason(e)}") from None
    try:
        yield tmp
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


def write_text_file(path: str | Path, text: str) -> None:
    """Writes an output file whole (through a temporary file), creating its parent directories.

    Raises:
        InputError: naming ``path`` and ``--out`` when it is a directory or cannot be written.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(str(path), "--out", "is a directory; give a file name")
    _refuse_a_file_above(path)
    remove_stale_partials(path)
    tmp = path.parent / f".{path.name}.partial-{os.getpid()}"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
    except OSError as e:
        raise InputError(str(path), "--out", f"cannot be written: {_os_reason(e)}") from None
    finally:
        if tmp.exists():
            tmp.unlink()
