"""Scenario files: YAML read strictly, ``base:`` inheritance, ``--set`` overrides."""

from __future__ import annotations

import functools
import math
import re
from pathlib import Path
from typing import Any

import yaml
from pydantic import (
    ValidationError,
)

from agvsim.constants import SCENARIOS_DIR
from agvsim.errors import InputError
from agvsim.scenario.checks import check_consistency
from agvsim.scenario.schema import Scenario

# --- loading --------------------------------------------------------------------------------------


_PLAIN_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


@functools.cache
def _schema() -> dict[str, Any]:
    return Scenario.model_json_schema()


def _deref(node: dict[str, Any] | None, defs: dict[str, Any]) -> dict[str, Any] | None:
    """The node with its ``$ref`` followed, and of ``X | None`` the ``X``."""
    while node is not None:
        if "$ref" in node:
            node = defs.get(node["$ref"].removeprefix("#/$defs/"))
        elif "anyOf" in node:
            node = next((a for a in node["anyOf"] if a.get("type") != "null"), None)
        else:
            break
    return node


def _walk(
    loc: tuple[Any, ...], schema: dict[str, Any] | None = None
) -> tuple[str, dict[str, Any] | None]:
    """A location as a dotted field path (``corridor.interference[0].width_m``), and its node.

    Following ``schema``, the tags that pydantic puts in the location of a discriminated union's
    error (``interference[0].window.width_m``) are left out. A key that is not a plain name (with
    a space, a dot, a number) is quoted, so that the path still reads as one.
    """
    defs = schema.get("$defs", {}) if schema else {}
    node = schema
    out = ""
    for part in loc:
        members = [a for a in (node or {}).get("anyOf", []) if a.get("type") != "null"]
        if isinstance(part, str) and len(members) > 1:
            continue  # pydantic names a plain union's member that failed: not a field
        node = _deref(node, defs)
        one_of = (node or {}).get("oneOf", [])
        if isinstance(part, str) and one_of and "discriminator" not in node:
            # A callable discriminator's tag (perception.camera_mount: a name or a section):
            # not a field; what follows it is the section's.
            sections = [m for m in one_of if "$ref" in m]
            node = sections[0] if len(sections) == 1 else None
            continue
        tags = (node or {}).get("discriminator", {}).get("mapping", {})
        if isinstance(part, str) and part in tags:
            node = {"$ref": tags[part]}
        elif isinstance(part, int) and (node is None or "items" in node):
            out += f"[{part}]"
            node = node.get("items") if node else None
        else:
            plain = isinstance(part, str) and _PLAIN_KEY.fullmatch(part)
            out += (("." if out else "") + part) if plain else f"[{part!r}]"
            node = (node or {}).get("properties", {}).get(part) if isinstance(part, str) else None
    return out, _deref(node, defs)


def _loc(loc: tuple[Any, ...]) -> str:
    return _walk(loc)[0]


_INT_TAG = "tag:yaml.org,2002:int"
_FLOAT_TAG = "tag:yaml.org,2002:float"


def load_yaml_text(text: str, source: str, prefix: tuple[Any, ...] = ()) -> Any:
    """Parses YAML text (PyYAML's safe loader), refusing what YAML 1.1 reads surprisingly.

    Two things are refused, naming the field: a mapping key given twice (PyYAML keeps the
    last one silently), and a plain base-60 number such as ``1:5`` (YAML 1.1 reads it as 65;
    YAML 1.2 dropped them). A quoted ``"1:5"`` is a string as usual.

    Args:
        text: the YAML text.
        source: the file (or ``--set``, ``--grid``) for the error.
        prefix: the field path of the text's top level (a ``--set`` value's key).

    Raises:
        InputError: for the two cases above; ``yaml.YAMLError`` (and ``RecursionError``) from
            the parser pass through for the caller to report.
    """
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_nodes(node, source, prefix)
        return loader.construct_document(node)
    finally:
        loader.dispose()


def _check_nodes(root: yaml.Node, source: str, prefix: tuple[Any, ...]) -> None:
    """Duplicate keys and base-60 numbers anywhere under ``root`` (iteratively: no recursion)."""
    seen: set[int] = set()  # an alias repeats a node: look at each once
    stack: list[tuple[yaml.Node, tuple[Any, ...]]] = [(root, prefix)]
    while stack:
        node, loc = stack.pop()
        if id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, yaml.ScalarNode):
            if node.tag in (_INT_TAG, _FLOAT_TAG) and node.style is None and ":" in node.value:
                raise InputError(
                    source,
                    _loc(loc),
                    f"{node.value} is a base-60 number in YAML 1.1 (not accepted here); write "
                    "the number in decimal, or quote it for a string",
                )
        elif isinstance(node, yaml.SequenceNode):
            stack.extend((item, (*loc, i)) for i, item in enumerate(node.value))
        elif isinstance(node, yaml.MappingNode):
            lines: dict[Any, int] = {}
            for key_node, value_node in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    stack.append((value_node, loc))
                    continue
                key = key_node.value if isinstance(key_node, yaml.ScalarNode) else id(key_node)
                line = key_node.start_mark.line + 1
                if key in lines:
                    raise InputError(
                        source,
                        _loc((*loc, key)),
                        f"duplicate key (at lines {lines[key]} and {line})",
                    )
                lines[key] = line
                stack.append((value_node, (*loc, key)))


def parse_override(text: str) -> tuple[list[str | int], Any]:
    """Parses ``key.path=value`` (value in YAML syntax; ``a.0.b`` indexes a list).

    Raises:
        InputError: when the text is not of that form.
    """
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise InputError("--set", text, "expected key.path=value")
    parts: list[str | int] = [int(p) if p.isdigit() else p for p in key.strip().split(".")]
    try:
        value = load_yaml_text(raw, "--set", tuple(parts)) if raw.strip() else None
    except (yaml.YAMLError, RecursionError) as e:
        raise InputError("--set", key, f"value is not valid YAML: {e}") from None
    return parts, value


def apply_overrides(data: dict[str, Any], overrides: list[str], source: str) -> dict[str, Any]:
    """Applies ``--set`` overrides to the raw scenario mapping (before validation)."""
    for text in overrides:
        parts, value = parse_override(text)
        node: Any = data
        for depth, part in enumerate(parts[:-1]):
            child = _child(node, part)
            if child is None:
                child = [] if isinstance(parts[depth + 1], int) else {}
                _set_child(node, part, child, source, parts[: depth + 1])
            node = child
        _set_child(node, parts[-1], value, source, parts)
    return data


def _child(node: Any, part: str | int) -> Any:
    if isinstance(node, dict):
        return node.get(part if isinstance(part, str) else str(part))
    if isinstance(node, list) and isinstance(part, int) and part < len(node):
        return node[part]
    return None


def _set_child(node: Any, part: str | int, value: Any, source: str, parts: list) -> None:
    field = _loc(tuple(parts))
    if isinstance(node, dict):
        node[part if isinstance(part, str) else str(part)] = value
    elif isinstance(node, list) and isinstance(part, int):
        if part < len(node):
            node[part] = value
        elif part == len(node):
            node.append(value)
        else:
            raise InputError(
                source, field, f"index {part} is past the end of a list of {len(node)}"
            )
    else:
        raise InputError(source, field, "cannot set a field inside a value that is not a mapping")


def read_yaml(path: Path) -> dict[str, Any]:
    """Reads a scenario file into a mapping; raises :class:`InputError` on every failure."""
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        shipped = ""
        if path.parent == Path("."):
            names = sorted(p.stem for p in SCENARIOS_DIR.glob("*.yaml"))
            shipped = f" (nor a shipped scenario: {', '.join(names)})"
        raise InputError(source, "", f"file not found{shipped}") from None
    except IsADirectoryError:
        raise InputError(source, "", "is a directory, not a scenario file") from None
    except UnicodeDecodeError:
        raise InputError(source, "", "not a text file (UTF-8 expected)") from None
    except OSError as e:
        raise InputError(source, "", f"cannot read: {e.strerror}") from None
    try:
        data = load_yaml_text(text, source)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise InputError(source, "", f"malformed YAML{where}: {problem}") from None
    except RecursionError:
        # PyYAML composes nested collections recursively: a few hundred levels exhaust the stack.
        raise InputError(source, "", "malformed YAML: nested too deeply") from None
    if data is None:
        raise InputError(source, "", "empty scenario file")
    if not isinstance(data, dict):
        raise InputError(source, "", "the top level must be a mapping of scenario sections")
    return data


# Pydantic's bound errors and how a message writes the bound.
_BOUNDS = {"greater_than_equal": "≥", "less_than_equal": "≤", "greater_than": ">", "less_than": "<"}


def _bound_message(err: dict[str, Any]) -> str:
    """A bound error as ``got <value>; expected a number ≤ 100`` (NaN named as not a number)."""
    op = _BOUNDS[err["type"]]
    bound = next(iter((err.get("ctx") or {}).values()), None)
    value = err.get("input")
    if isinstance(bound, int | float):
        bound = f"{bound:g}"
    expected = f"a number {op} {bound}" if bound is not None else err["msg"]
    if isinstance(value, float) and math.isnan(value):
        return f"got NaN, which is not a number; expected {expected}"
    return f"got {value!r}; expected {expected}"


class Override(str):
    """A ``key.path=value`` override that remembers where it was given (for messages).

    A plain ``str`` override came from ``--set``; others say so: ``Override("seed=3", "--seed 3")``,
    ``Override("control.K1=2", "--grid control.K1=2")``, an env's ``overrides=``.
    """

    origin: str

    def __new__(cls, text: str, origin: str) -> Override:
        """The override ``text``, given as ``origin``."""
        obj = super().__new__(cls, text)
        obj.origin = origin
        return obj


def _origin(override: str) -> str:
    return getattr(override, "origin", None) or f"--set {override}"


def _given(overrides: list[str], field: str) -> str:
    """What was given that the error about ``field`` comes from: ``with --seed -1``, ...

    The override that set the field (or a mapping around it, or a field inside it) when there is
    one; otherwise every override given.
    """

    def norm(path: str) -> str:
        return path.replace("[", ".").replace("]", "").strip()

    target = norm(field)
    for o in reversed(overrides):
        key = norm(o.partition("=")[0])
        if key and (target == key or target.startswith(key + ".") or key.startswith(target + ".")):
            return f"with {_origin(o)}"
    return "with " + ", ".join(dict.fromkeys(_origin(o) for o in overrides))


def scenario_from_mapping(data: dict[str, Any], source: str) -> Scenario:
    """Validates a raw mapping into a :class:`Scenario` and checks its consistency."""
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as e:
        err = e.errors()[0]
        field, node = _walk(tuple(err["loc"]), _schema())
        msg = err["msg"]
        if err["type"] in _BOUNDS:
            msg = _bound_message(err)
        elif err["type"] == "extra_forbidden":
            msg = "unknown key"
        elif err["type"] in ("union_tag_invalid", "union_tag_not_found"):
            # Name the tag field itself (``interference[0].kind``) and what it may be.
            key = err["ctx"]["discriminator"].strip("'")
            tags = ", ".join((node or {}).get("discriminator", {}).get("mapping", {}))
            field = f"{field}.{key}"
            given = "expected" if err["type"] == "union_tag_invalid" else "required,"
            msg = f"{given} one of: {tags}" if tags else err["msg"]
        raise InputError(source, field, msg) from None
    check_consistency(scenario, source)
    return scenario


def resolve_scenario_path(path: str | Path) -> Path:
    """``path``, or the shipped scenario of that name when ``path`` is a bare file name not found.

    So ``agvsim run paper_corridor.yaml`` (or ``paper_corridor``) works from any directory; a
    file of that name in the working directory comes first.
    """
    path = Path(path)
    if path.parent == Path(".") and not path.exists():
        for name in (path.name, f"{path.name}.yaml"):
            if (SCENARIOS_DIR / name).is_file():
                return SCENARIOS_DIR / name
    return path


# A scenario file may name another it builds on; chains longer than this are refused.
MAX_BASE_DEPTH = 8


def _base_path(base: Any, child: Path) -> Path:
    """The file a ``base:`` key names: relative to the file that names it, else a shipped one."""
    if not isinstance(base, str) or not base.strip():
        raise InputError(str(child), "base", "must be the file name of the scenario to build on")
    path = child.parent / base
    if not path.exists() and (SCENARIOS_DIR / base).is_file():
        return SCENARIOS_DIR / base
    return path


def merge_mappings(base: dict[str, Any], child: dict[str, Any]) -> dict[str, Any]:
    """``child`` over ``base``: mappings merge key by key, anything else (lists too) replaces."""
    out = dict(base)
    for key, value in child.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge_mappings(out[key], value)
        else:
            out[key] = value
    return out


def _anchor_paths(data: dict[str, Any], path: Path) -> None:
    """Anchors the relative file paths a scenario file names at that scenario file.

    A file a scenario file names (``reality.calibrated_intrinsics``), when relative, is relative
    to that scenario file: made absolute here (where it exists there).
    """
    reality = data.get("reality")
    value = reality.get("calibrated_intrinsics") if isinstance(reality, dict) else None
    if isinstance(value, str) and not Path(value).is_absolute():
        anchored = path.parent / value
        if anchored.exists():
            reality["calibrated_intrinsics"] = str(anchored.resolve())


def read_scenario_file(path: Path) -> dict[str, Any]:
    """:func:`read_yaml` with the ``base:`` chain resolved: the file's mapping over its base's.

    A file's ``base`` names the scenario it builds on (a path relative to the file, or a shipped
    scenario's name); the base may have one in turn. Every failure in the chain (a missing base,
    a cycle, a chain deeper than :data:`MAX_BASE_DEPTH`) is an :class:`InputError` naming the
    file whose ``base`` is at fault.
    """
    chain: list[Path] = []
    layers: list[dict[str, Any]] = []
    current = path
    while True:
        data = read_yaml(current)
        _anchor_paths(data, current)
        chain.append(current)
        layers.append(data)
        if "base" not in data:
            break
        parent = _base_path(data.pop("base"), current)
        if not parent.is_file():
            raise InputError(str(current), "base", f"{parent}: file not found")
        if any(parent.resolve() == p.resolve() for p in chain):
            raise InputError(str(current), "base", f"{parent} builds on itself (a cycle)")
        if len(chain) > MAX_BASE_DEPTH:
            raise InputError(str(path), "base", f"more than {MAX_BASE_DEPTH} files deep")
        current = parent
    merged: dict[str, Any] = {}
    for layer in reversed(layers):
        merged = merge_mappings(merged, layer)
    return merged


def load_scenario(path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Loads, overrides, validates and checks a scenario file.

    Args:
        path: the YAML file; a bare name not in the working directory may name a shipped
            scenario (:func:`resolve_scenario_path`). Its ``base:`` key, if any, names the
            scenario it builds on (:func:`read_scenario_file`).
        overrides: ``key.path=value`` strings, applied in order before validation.

    Raises:
        InputError: on any bad input, naming the file and the field.
    """
    path = resolve_scenario_path(path)
    data = read_scenario_file(path)
    overrides = list(overrides or [])
    source = str(path) if not overrides else f"{path} (with --set)"
    try:
        data = apply_overrides(data, overrides, source)
        return scenario_from_mapping(data, source)
    except InputError as e:
        if overrides and e.source == source:  # name what was given, and where
            e.source = f"{path} ({_given(overrides, e.field)})"
        raise


def dump_scenario(scenario: Scenario) -> str:
    """The resolved scenario as YAML: every field, defaults included; it loads back unchanged."""
    return yaml.safe_dump(scenario.model_dump(mode="json"), sort_keys=False, allow_unicode=True)
