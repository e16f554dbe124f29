"""Files that a crash can leave half-written: the tune journal and a sweep's ``results.csv``.

Both are append-only, one record per line, and each record is written whole with one ``write``
that ends in its newline (and flushed). A crash (kill -9, power loss) can therefore leave only
one kind of damage: a last line without its newline. That record was never committed: it is
dropped (the file is cut back to its last newline) with a one-line notice, and the work it
recorded is done again. Anything else that is damaged (garbage, a line cut out of the middle,
binary bytes, a missing header) was not made by a crash of ours: it is bad input naming the file
and the line (or row), and the file is left exactly as it is.
"""

from __future__ import annotations

import csv
import io
import json
import os
import sys
from pathlib import Path

from agvsim.errors import InputError

_NOT_WRITTEN = "not resuming, and the file is left as it is"


def drop_torn_tail(path: Path, what: str) -> bool:
    """Cuts ``path`` back to its last newline when its last line has none (a torn record).

    Args:
        path: an append-only file of newline-terminated records.
        what: how the notice names a record (``record``, ``row``).

    Returns:
        True when a torn record was dropped (and a notice printed on stderr).
    """
    with open(path, "rb") as f:
        data = f.read()
    if not data or data.endswith(b"\n"):
        return False
    keep = data.rfind(b"\n") + 1
    lineno = data.count(b"\n") + 1
    with open(path, "r+b") as f:
        f.truncate(keep)
        f.flush()
        os.fsync(f.fileno())
    print(
        f"agvsim: {path}: line {lineno}: dropped a torn last {what} ({len(data) - keep} bytes "
        "without their newline: a crash cut it short, it was never committed)",
        file=sys.stderr,
    )
    return True


def check_journal(path: Path) -> None:
    """Checks an Optuna journal file before the study is opened (and written to).

    A torn final record is dropped (:func:`drop_torn_tail`); every other line must be a JSON
    object with an ``op_code``, the records Optuna's ``JournalFileBackend`` writes.

    Raises:
        InputError: naming the file and the line of the first damaged record.
    """
    if not path.is_file():
        return
    drop_torn_tail(path, "record")
    with open(path, "rb") as f:
        for lineno, raw in enumerate(f, start=1):
            try:
                record = json.loads(raw.decode("utf-8"))
            except UnicodeDecodeError:
                reason = "binary bytes, not a journal record"
            except json.JSONDecodeError as e:
                reason = f"not a journal record ({e.msg} at column {e.colno})"
            else:
                if isinstance(record, dict) and "op_code" in record:
                    continue
                reason = "not a journal record (no op_code)"
            raise InputError(str(path), f"line {lineno}", f"damaged: {reason}; {_NOT_WRITTEN}")


def csv_line(cells: list[str]) -> bytes:
    """One CSV row as the bytes of a whole line (ending in its newline)."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(cells)
    return buf.getvalue().encode("utf-8")


def append_line(path: Path, line: bytes) -> None:
    """Appends a whole line with one ``write`` and flushes it to the disk.

    A reader then sees the whole line or a torn one without its newline, never half of one that
    looks whole.
    """
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, line)
        os.fsync(fd)
    finally:
        os.close(fd)


def read_results_checked(
    path: Path, first_columns: tuple[str, ...], statuses: tuple[str, ...]
) -> list[dict[str, str]]:
    """Rows of a sweep's ``results.csv``, checked row by row (a torn last row is dropped).

    Args:
        path: the file (missing: no rows).
        first_columns: the columns its header must begin with (``point``, ``seed``).
        statuses: the values a row's ``status`` may take.

    Raises:
        InputError: naming the file and the row (the header is row 1) of the first damage.
    """
    if not path.exists():
        return []
    drop_torn_tail(path, "row")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        row = path.read_bytes()[: e.start].count(b"\n") + 1
        reason = f"damaged: binary bytes; {_NOT_WRITTEN}"
        raise InputError(str(path), f"row {row}", reason) from None
    if not text:
        return []
    if "\x00" in text:
        row = text[: text.index("\x00")].count("\n") + 1
        raise InputError(str(path), f"row {row}", f"damaged: binary bytes; {_NOT_WRITTEN}")
    lines = text.split("\n")[:-1]  # every line ends in its newline now
    try:
        header = next(csv.reader([lines[0]]))
    except (csv.Error, IndexError):
        header = []
    if tuple(header[: len(first_columns)]) != first_columns:
        raise InputError(
            str(path),
            "row 1",
            f"damaged: no header (expected it to begin {','.join(first_columns)}); {_NOT_WRITTEN}",
        )
    rows = []
    for number, line in enumerate(lines[1:], start=2):
        try:
            cells = next(csv.reader([line]))
        except csv.Error as e:
            cells, reason = [], f"not a CSV row ({e})"
        else:
            reason = _row_problem(header, cells, statuses)
        if reason:
            raise InputError(str(path), f"row {number}", f"damaged: {reason}; {_NOT_WRITTEN}")
        rows.append(dict(zip(header, cells, strict=True)))
    return rows


def _row_problem(header: list[str], cells: list[str], statuses: tuple[str, ...]) -> str:
    """What is wrong with one row of ``results.csv`` ("" when nothing)."""
    if len(cells) != len(header):
        return f"{len(cells)} cells where the header has {len(header)}"
    row = dict(zip(header, cells, strict=True))
    for key in ("point", "seed"):
        if not row[key].lstrip("-").isdigit():
            return f"{key} {row[key]!r} is not a whole number"
    if "status" in row and row["status"] not in statuses:
        return f"status {row['status']!r} is not one of {', '.join(statuses)}"
    return ""
