"""agvsim.frozen.quick_init: the same objects as the dataclass's own __init__, still frozen."""

from __future__ import annotations

import copy
import dataclasses

import pytest

from agvsim.frozen import quick_init


def _pair(**options):
    def make():
        @dataclasses.dataclass(frozen=True, **options)
        class Record:
            a: int
            b: tuple = (1, 2)
            c: list = dataclasses.field(default_factory=list)

        return Record

    return make(), quick_init(make())


@pytest.mark.parametrize("kw_only", [False, True])
def test_quick_init_makes_the_same_objects(kw_only):
    plain, quick = _pair(kw_only=kw_only)
    for kwargs in ({"a": 1}, {"a": 1, "b": (3,)}, {"a": 2, "c": [4]}):
        p, q = plain(**kwargs), quick(**kwargs)
        assert vars(p) == vars(q) and repr(p).split("(", 1)[1] == repr(q).split("(", 1)[1]
        assert copy.deepcopy(q) == q
        assert dataclasses.replace(q, a=5).a == 5
        with pytest.raises(dataclasses.FrozenInstanceError):
            q.a = 3  # type: ignore[misc]
    assert quick(a=1).c is not quick(a=1).c  # a new list each time
    if kw_only:
        with pytest.raises(TypeError):
            quick(1)
    else:
        assert quick(1, (2,), [3]) == quick(a=1, b=(2,), c=[3])


def test_quick_init_leaves_what_it_cannot_serve():
    @dataclasses.dataclass(frozen=True)
    class Checked:
        a: int

        def __post_init__(self) -> None:
            pass

    init = Checked.__init__
    assert quick_init(Checked).__init__ is init
