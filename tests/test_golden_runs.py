"""Analytic runs bit for bit the same as the code the digests came from (tests/golden.py)."""

from __future__ import annotations

import json

import pytest

from .golden import CASES, GOLDEN, digest


@pytest.mark.parametrize("name", sorted(CASES))
def test_run_matches_golden_digest(name: str) -> None:
    expected = json.loads(GOLDEN.read_text(encoding="utf-8"))[name]
    assert digest(name) == expected
