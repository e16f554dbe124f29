"""MkDocs hooks: the reference pages' tables, generated from the code at every build.

A page asks for a generated block with a marker line of its own; the build replaces the line:

- ``<!-- generated:scenario-fields -->``: every field of the scenario schema
  (:class:`agvsim.scenario.Scenario`, pydantic), section by section, with its type, unit,
  default, bounds and description;
- ``<!-- generated:cli -->``: every command and subcommand of the argparse parsers in
  :data:`CLI_PARSERS`, with its usage and each argument's default, choices and help.

Both walk the code generically (every field, every subparser), so a new field or command shows up
without an edit here. ``tests/test_docs.py`` checks them.
"""

from __future__ import annotations

import argparse
import importlib
import types
import typing
from collections.abc import Callable, Iterator
from typing import Any

import annotated_types
from pydantic import BaseModel
from pydantic.fields import FieldInfo

# The command lines the CLI page documents: (how it is invoked, "module:function" building it).
CLI_PARSERS = (
    ("agvsim", "agvsim.cli:build_parser"),
    ("python -m agvsim.tools.rl", "agvsim.tools.rl:build_parser"),
)

# Field-name suffix → unit (longest suffix first wins). A field's unit is in its name.
UNITS = {
    "_nms_per_rad": "N·m·s/rad",
    "_nm_per_rad": "N·m/rad",
    "_per_10m": "1 / 10 m",
    "_kgm2": "kg·m²",
    "_mps2": "m/s²",
    "_percent": "%",
    "_mps": "m/s",
    "_dps": "°/s",
    "_deg": "°",
    "_rad": "rad",
    "_mhz": "MHz",
    "_hz": "Hz",
    "_ms": "ms",
    "_px": "px",
    "_kg": "kg",
    "_rgb": "RGB, 0–1",
    "_m": "m",
    "_s": "s",
    "_h": "h",
}

MARKERS: dict[str, Callable[[], str]] = {}


def _marker(name: str) -> Callable[[Callable[[], str]], Callable[[], str]]:
    def register(fn: Callable[[], str]) -> Callable[[], str]:
        MARKERS[f"<!-- generated:{name} -->"] = fn
        return fn

    return register


def on_page_markdown(markdown: str, **_: Any) -> str:
    """MkDocs event: replaces each marker line of a page with its generated block."""
    for marker, generate in MARKERS.items():
        if marker in markdown:
            markdown = markdown.replace(marker, generate())
    return markdown


# --- the scenario fields ----------------------------------------------------------------------


def unit_of(name: str) -> str:
    """The unit a field's name carries (``speed_mps`` → m/s), or "" when it carries none."""
    if name == "rgb":
        return UNITS["_rgb"]
    for suffix in sorted(UNITS, key=len, reverse=True):
        if name.endswith(suffix):
            return UNITS[suffix]
    return ""


def _is_model(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _strip(tp: Any) -> tuple[Any, list[Any]]:
    """``Annotated[T, ...]`` → (T, its metadata, FieldInfo's flattened); anything else as is."""
    meta: list[Any] = []
    while typing.get_origin(tp) is typing.Annotated:
        tp, *extra = typing.get_args(tp)
        for m in extra:
            meta.extend(m.metadata if isinstance(m, FieldInfo) else [m])
    return tp, meta


def _bounds(meta: list[Any]) -> list[str]:
    out = []
    for m in meta:
        for attr, sign in (("ge", "≥"), ("gt", ">"), ("le", "≤"), ("lt", "<")):
            if isinstance(m, getattr(annotated_types, attr.capitalize())):
                out.append(f"{sign} {getattr(m, attr):g}")
    return out


def _lengths(meta: list[Any]) -> str:
    lo = next((m.min_length for m in meta if isinstance(m, annotated_types.MinLen)), None)
    hi = next((m.max_length for m in meta if isinstance(m, annotated_types.MaxLen)), None)
    if lo is not None and lo == hi:
        return f"{lo} items"
    parts = ([f"≥ {lo} items"] if lo else []) + ([f"≤ {hi} items"] if hi is not None else [])
    return ", ".join(parts)


def describe_type(tp: Any, field_meta: list[Any] | None = None) -> tuple[str, str]:
    """A field's annotation in words, and its bounds (its own ``field_meta``, a list's items)."""
    tp, meta = _strip(tp)
    meta = [*(field_meta or []), *meta]
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        kinds = [describe_type(a) for a in args if a is not type(None)]
        text = " or ".join(k for k, _ in kinds)
        bounds = "; ".join(b for _, b in kinds if b)
        if type(None) in args:
            text += " or null"
        return text, "; ".join(x for x in (", ".join(_bounds(meta)), bounds) if x)
    if origin is typing.Literal:
        return "one of " + ", ".join(f"`{a}`" for a in args), ""
    if origin in (list, tuple):
        _, item_meta = _strip(args[0]) if args else (Any, [])
        name, item_bounds = describe_type(args[0]) if args else ("any", "")
        each = ", ".join(_bounds(item_meta)) or item_bounds
        bounds = ", ".join(x for x in (_lengths(meta), f"each {each}" if each else "") if x)
        return f"list of {name}", bounds
    if origin is dict:
        return "mapping", ""
    if _is_model(tp):
        return f"[`{tp.__name__}`](#{_anchor_of(tp)})", ", ".join(_bounds(meta))
    return getattr(tp, "__name__", str(tp)), ", ".join(_bounds(meta))


def _anchor_of(model: type[BaseModel]) -> str:
    return "model-" + model.__name__.lower()


def _default(field: FieldInfo) -> str:
    if field.is_required():
        return "required"
    value = field.get_default(call_default_factory=True)
    if isinstance(value, BaseModel):
        return "(section)"
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    return f"`{value!r}`" if isinstance(value, str | list | dict) else str(value)


def _md(text: str) -> str:
    return " ".join(text.replace("|", "\\|").split())


def _sections(
    model: type[BaseModel], path: str
) -> Iterator[tuple[str, type[BaseModel], list[tuple[str, FieldInfo]]]]:
    """(dotted path, model, its fields) for the model and every section and item model below it."""
    fields = list(model.model_fields.items())
    yield path, model, fields
    for name, field in fields:
        for sub in _alternatives(field.annotation):
            if _is_model(sub):
                yield from _sections(sub, f"{path}{name}.")
            elif typing.get_origin(sub) in (list, tuple):
                for item in _alternatives(typing.get_args(sub)[0]):
                    if _is_model(item):
                        yield from _sections(item, f"{path}{name}[].")


def _alternatives(tp: Any) -> list[Any]:
    """The types a field may hold: a union's members (null left out), or the type itself."""
    tp, _ = _strip(tp)
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return [_strip(a)[0] for a in typing.get_args(tp) if a is not type(None)]
    return [tp]


def _row(path: str, name: str, field: FieldInfo) -> dict[str, str]:
    kind, bounds = describe_type(field.annotation, list(field.metadata))
    return {
        "path": path + name,
        "type": kind,
        "unit": unit_of(name),
        "default": _default(field),
        "bounds": bounds,
        "description": _md(field.description or ""),
    }


def field_rows(model: type[BaseModel] | None = None) -> list[dict[str, str]]:
    """One row per field of the scenario schema (or of ``model``), in the order of the page.

    A list whose items are one of several sections (``corridor.interference``) has a row per
    field of each: the same path may come more than once.
    """
    if model is None:
        from agvsim.scenario import Scenario

        model = Scenario
    return [_row(path, n, f) for path, _, fields in _sections(model, "") for n, f in fields]


@_marker("scenario-fields")
def scenario_reference() -> str:
    """Markdown: one table per section of the scenario schema."""
    from agvsim.scenario import Scenario

    out = []
    for path, model, fields in _sections(Scenario, ""):
        title = f"`{path.rstrip('.')}` ({model.__name__})" if path else "top level"
        doc = _md((model.__doc__ or "").strip().split("\n\n")[0])
        out += [f"### {title} {{#{_anchor_of(model)}}}" if path else f"### {title}", ""]
        out += [doc, ""]
        out += [
            "| field | type | unit | default | bounds | description |",
            "|---|---|---|---|---|---|",
        ]
        for name, field in fields:
            r = _row(path, name, field)
            cells = [f"`{name}`", _md(r["type"]), r["unit"], _md(r["default"]), r["bounds"]]
            out.append("| " + " | ".join([*cells, r["description"]]) + " |")
        out.append("")
    return "\n".join(_dedupe_anchors(out))


def _dedupe_anchors(lines: list[str]) -> list[str]:
    """A model used in two places (e.g. a colour) keeps its anchor at its first heading only."""
    seen: set[str] = set()
    out = []
    for line in lines:
        if line.startswith("### ") and "{#" in line:
            anchor = line[line.index("{#") + 2 : -1]
            if anchor in seen:
                line = line[: line.index(" {#")]
            seen.add(anchor)
        out.append(line)
    return out


# --- the command line -------------------------------------------------------------------------


def _load(ref: str) -> argparse.ArgumentParser:
    module, func = ref.split(":")
    return getattr(importlib.import_module(module), func)()


def _subcommands(parser: argparse.ArgumentParser) -> list[tuple[str, str, argparse.ArgumentParser]]:
    """(name, help, parser) of each subcommand, in the order they were added."""
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help or "" for a in action._choices_actions}
            out += [(name, helps.get(name, ""), p) for name, p in action.choices.items()]
    return out


def _argument_row(action: argparse.Action) -> str | None:
    if isinstance(action, argparse._HelpAction | argparse._SubParsersAction):
        return None
    name = ", ".join(f"`{o}`" for o in action.option_strings) or f"`{action.dest}`"
    if action.option_strings and action.nargs != 0 and not action.choices:
        name += f" `{action.metavar or action.dest.upper()}`"
    elif not action.option_strings and action.nargs in ("+", "*", "?"):
        name += f" ({'one or more' if action.nargs == '+' else 'optional'})"
    choices = ", ".join(f"`{c}`" for c in action.choices) if action.choices else ""
    d = action.default
    empty = d is None or d is False or d is argparse.SUPPRESS or (isinstance(d, list) and not d)
    if isinstance(action, argparse._VersionAction) or empty:
        default = "required" if getattr(action, "required", False) else ""
    else:
        default = f"`{d}`"
    help_text = (action.help or "") % {"default": d, "prog": ""} if action.help else ""
    return f"| {name} | {choices} | {default} | {_md(help_text)} |"


def _command_block(title: str, help_text: str, parser: argparse.ArgumentParser) -> list[str]:
    out = [f"### `{title}`", ""]
    if help_text or parser.description:
        out += [_md(help_text or parser.description or ""), ""]
    usage = " ".join(parser.format_usage().split())
    out += ["```text", usage, "```", ""]
    rows = [r for r in map(_argument_row, parser._actions) if r]
    if rows:
        out += ["| argument | choices | default | what it does |", "|---|---|---|---|", *rows, ""]
    return out


@_marker("cli")
def cli_reference() -> str:
    """Markdown: every command line of :data:`CLI_PARSERS`, each subcommand with its arguments."""
    out = []
    for prog, ref in CLI_PARSERS:
        parser = _load(ref)
        parser.prog = prog
        out += [f"## `{prog}`", ""]
        out += _command_block(prog, "", parser)[2:]
        for name, help_text, sub in _subcommands(parser):
            sub.prog = f"{prog} {name}"
            out += _command_block(f"{prog} {name}", help_text, sub)
    return "\n".join(out)
