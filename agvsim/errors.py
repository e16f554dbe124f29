"""Errors a user can cause. The CLI turns them into one line and exit code 2."""

from __future__ import annotations


class InputError(Exception):
    """Bad input: a file, a field and what is wrong with it.

    Args:
        source: the file (or other origin, e.g. ``--set``) the bad value came from.
        field: dotted path of the offending field (``control.K1``), or ``""`` for the whole file.
        message: what is wrong, in words a user can act on.
    """

    def __init__(self, source: str, field: str, message: str) -> None:
        self.source = source
        self.field = field
        self.message = message
        super().__init__(str(self))

    def __str__(self) -> str:
        where = f"{self.source}: {self.field}" if self.field else self.source
        return f"{where}: {self.message}"
