"""Writes a benchmark's figures into docs/performance.md, the one page that holds them.

Each benchmark ends with ``record.run(NAME, main, HEADLINES)``: it runs ``main()`` as before,
printing as before, and, when ``AGVSIM_BENCH_DOCS`` names a file (``make bench`` sets it to
``docs/performance.md``), replaces two things there:

- the benchmark's row of the table between ``<!-- bench:table -->`` and ``<!-- /bench:table -->``
  (the row whose first cell is ``NAME``): the lines it printed that start with one of its
  ``HEADLINES`` prefixes, the date, the command line and the machine's load average;
- its full output, between ``<!-- bench:NAME -->`` and ``<!-- /bench:NAME -->``.

A run by hand (``python benchmarks/bench_x.py --frames 10``) leaves the page alone unless asked.
"""

from __future__ import annotations

import contextlib
import io
import os
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

ENV = "AGVSIM_BENCH_DOCS"
TABLE = "table"


def _markers(name: str) -> tuple[str, str]:
    return f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"


def replace_block(text: str, name: str, body: str) -> str:
    """``text`` with the lines between ``name``'s two markers replaced by ``body``.

    Raises:
        ValueError: when the markers are missing, repeated or out of order.
    """
    start, end = _markers(name)
    if text.count(start) != 1 or text.count(end) != 1 or text.index(start) > text.index(end):
        raise ValueError(f"expected one {start} ... {end} block")
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{start}\n{body.strip()}\n{end}{tail}"


def block(text: str, name: str) -> str:
    """The lines between ``name``'s two markers."""
    start, end = _markers(name)
    return text.split(start, 1)[1].split(end, 1)[0].strip()


def replace_row(table: str, name: str, cells: Sequence[str]) -> str:
    """A Markdown table with the row whose first cell is `` `name` `` replaced (or appended)."""
    row = "| " + " | ".join([f"`{name}`", *(c.replace("|", "\\|") for c in cells)]) + " |"
    lines = table.strip().splitlines()
    for i, line in enumerate(lines):
        if line.startswith(f"| `{name}` |"):
            lines[i] = row
            break
    else:
        lines.append(row)
    return "\n".join(lines)


def headline(output: str, prefixes: Sequence[str]) -> str:
    """The printed lines that start with one of ``prefixes`` (stripped), joined by ``<br>``."""
    lines = [ln.strip() for ln in output.splitlines()]
    picked = [ln for ln in lines if ln and any(ln.startswith(p) for p in prefixes)]
    return "<br>".join(" ".join(ln.split()) for ln in picked)


def update(text: str, name: str, output: str, prefixes: Sequence[str], command: str) -> str:
    """The page ``text`` with ``name``'s row and output block replaced."""
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    when = time.strftime("%Y-%m-%d", time.gmtime())
    measured = f"{when}, load {load}, {os.cpu_count()} cores"
    figures = headline(output, prefixes) or "(no headline line printed)"
    table = replace_row(block(text, TABLE), name, [figures, measured])
    text = replace_block(text, TABLE, table)
    body = f"`{command}` ({measured}):\n\n```text\n{output.rstrip()}\n```"
    return replace_block(text, name, body)


class _Tee(io.TextIOBase):
    def __init__(self, *streams: io.TextIOBase) -> None:
        self.streams = streams

    def write(self, s: str) -> int:
        for stream in self.streams:
            stream.write(s)
        return len(s)

    def flush(self) -> None:
        for stream in self.streams:
            stream.flush()


def run(name: str, main: Callable[[], None], prefixes: Sequence[str]) -> None:
    """Runs a benchmark's ``main`` and, when ``AGVSIM_BENCH_DOCS`` is set, records its figures."""
    page = os.environ.get(ENV)
    if not page:
        main()
        return
    captured = io.StringIO()
    with contextlib.redirect_stdout(_Tee(sys.stdout, captured)):
        main()
    command = " ".join(["python", *map(shlex.quote, [_relative(sys.argv[0]), *sys.argv[1:]])])
    path = Path(page)
    text = update(path.read_text(encoding="utf-8"), name, captured.getvalue(), prefixes, command)
    path.write_text(text, encoding="utf-8")
    print(f"recorded in {path}")


def _relative(script: str) -> str:
    try:
        return str(Path(script).resolve().relative_to(Path.cwd()))
    except ValueError:
        return script
