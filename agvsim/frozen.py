"""A quicker ``__init__`` for the frozen dataclasses made every tick (ticks, frames, estimates).

A frozen dataclass's generated ``__init__`` sets each field through ``object.__setattr__`` (its
own ``__setattr__`` refuses). :func:`quick_init` gives the class one that writes the fields
straight into the new instance's ``__dict__``: the same signature, defaults and resulting
object (equality, hash, repr, pickling and the refusal to assign afterwards are the
dataclass's own), in a third of the time.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

T = TypeVar("T")

_NO_DEFAULT = object()


def quick_init(cls: type[T]) -> type[T]:
    """Replaces a frozen dataclass's ``__init__`` by one writing its ``__dict__`` directly.

    Classes it cannot serve as the generated one does (slots, ``__post_init__``, fields left
    out of ``__init__``) are returned unchanged.
    """
    fields = dataclasses.fields(cls)  # type: ignore[arg-type]
    if (
        "__slots__" in cls.__dict__
        or hasattr(cls, "__post_init__")
        or any(not f.init for f in fields)
    ):
        return cls
    namespace: dict[str, Any] = {"_NO_DEFAULT": _NO_DEFAULT}
    positional: list[str] = []
    keyword: list[str] = []
    body: list[str] = []
    for f in fields:
        param = f.name
        if f.default is not dataclasses.MISSING:
            namespace[f"_default_{f.name}"] = f.default
            param = f"{f.name}=_default_{f.name}"
        elif f.default_factory is not dataclasses.MISSING:
            namespace[f"_factory_{f.name}"] = f.default_factory
            param = f"{f.name}=_NO_DEFAULT"
            body.append(f"    if {f.name} is _NO_DEFAULT:\n        {f.name} = _factory_{f.name}()")
        (keyword if f.kw_only else positional).append(param)
    params = ", ".join(["self", *positional, *(["*", *keyword] if keyword else [])])
    sets = "\n".join(f"    d[{f.name!r}] = {f.name}" for f in fields)
    source = f"def __init__({params}):\n" + "".join(b + "\n" for b in body)
    source += f"    d = self.__dict__\n{sets}\n"
    exec(source, namespace)
    init = namespace["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__doc__ = cls.__init__.__doc__
    setattr(cls, "__init__", init)  # noqa: B010 (mypy: no assigning to a method)
    return cls
