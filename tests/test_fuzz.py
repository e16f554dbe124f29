"""Property-based fuzzing of scenario input (Hypothesis).

Scenarios are generated from the live JSON Schema (``agvsim schema``): each either validates and
runs one simulated second with the analytic sensor, or is refused with exit code 2 and one line
that names the file and a field. Random bytes and random YAML as scenario files are refused the
same way. Nothing ends in a traceback.

Objects and lists of objects are walked here, their leaves drawn by hypothesis-jsonschema's
``from_schema``: its own object generator calls a private Hypothesis API that Hypothesis 6.170
removed (``AttributeError: 'many' object has no attribute 'more'``).
"""

from __future__ import annotations

import copy
import csv
import itertools
import json
import math
import re
import warnings
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st
from hypothesis_jsonschema import from_schema

from agvsim.cli import main
from agvsim.scenario import Scenario, load_scenario
from agvsim.tools.runner import TRAJECTORY_COLUMNS

from .conftest import SCENARIOS

SCHEMA: dict[str, Any] = Scenario.model_json_schema()
DEFS: dict[str, Any] = SCHEMA["$defs"]
TOP_KEYS = frozenset(SCHEMA["properties"])
SHIPPED = {p.name: yaml.safe_load(p.read_text(encoding="utf-8")) for p in SCENARIOS.glob("*.yaml")}
BASES = ["paper_corridor.yaml", *sorted(set(SHIPPED) - {"paper_corridor.yaml"})]

# Deterministic in CI: the same examples every run, none replayed from a local database.
FUZZ = settings(
    deadline=None,
    derandomize=True,
    database=None,
    print_blob=False,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
# At most this many items in a generated list of objects (obstacles, schedule, interference).
MAX_ITEMS = 3
_counter = itertools.count()


# --- strategies from the schema -------------------------------------------------------------------


def _resolve(node: dict[str, Any]) -> dict[str, Any]:
    """The node with its ``$ref`` replaced by the definition (siblings like ``default`` kept)."""
    while "$ref" in node:
        target = DEFS[node["$ref"].removeprefix("#/$defs/")]
        node = {**target, **{k: v for k, v in node.items() if k != "$ref"}}
    return node


def _alternatives(node: dict[str, Any]) -> list[dict[str, Any]]:
    return node.get("anyOf") or node.get("oneOf") or []


def _structured(node: dict[str, Any]) -> bool:
    """Whether the node holds an object somewhere (then it is walked here, not by from_schema)."""
    node = _resolve(node)
    if node.get("type") == "object":
        return True
    if node.get("type") == "array" and isinstance(node.get("items"), dict):
        return _structured(node["items"])
    return any(_structured(alt) for alt in _alternatives(node))


def from_node(node: dict[str, Any]) -> st.SearchStrategy[Any]:
    """Values valid for one schema node (objects: any subset of their optional keys)."""
    node = _resolve(node)
    if any(_structured(alt) for alt in _alternatives(node)):
        return st.one_of([from_node(alt) for alt in _alternatives(node)])
    if node.get("type") == "object":
        props = node.get("properties", {})
        required = set(node.get("required", []))
        return st.fixed_dictionaries(
            {k: from_node(v) for k, v in props.items() if k in required},
            optional={k: from_node(v) for k, v in props.items() if k not in required},
        )
    if node.get("type") == "array" and _structured(node.get("items", {})):
        return st.lists(
            from_node(node["items"]),
            min_size=node.get("minItems", 0),
            max_size=min(node.get("maxItems", MAX_ITEMS), max(MAX_ITEMS, node.get("minItems", 0))),
        )
    leaf = {k: v for k, v in node.items() if k not in ("default", "title", "description")}
    return from_schema(leaf)


def _field_paths(node: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[tuple, dict]]:
    """Every property path below ``node`` (through objects, not lists) with its schema node."""
    node = _resolve(node)
    out = []
    for key, child in node.get("properties", {}).items():
        path = (*prefix, key)
        out.append((path, child))
        out.extend(_field_paths(child, path))
    return out


FIELD_PATHS = _field_paths(SCHEMA)


def _is_number(node: dict[str, Any]) -> bool:
    node = _resolve(node)
    return node.get("type") in ("number", "integer") or any(
        _is_number(alt) for alt in _alternatives(node)
    )


NUMBER_PATHS = [p for p, node in FIELD_PATHS if _is_number(node)]
EXTREMES = st.sampled_from(
    [
        math.nan,
        math.inf,
        -math.inf,
        1e308,
        -1e308,
        5e-324,
        -0.0,
        0,
        -1,
        2**63,
        -(2**63),
        2**64,
        10**30,
        True,
        None,
        "1.0",
        [],
        {},
    ]
)


def _set(data: dict[str, Any], path: tuple[str, ...], value: Any) -> None:
    node = data
    for key in path[:-1]:
        if not isinstance(node.get(key), dict):
            node[key] = {}
        node = node[key]
    node[path[-1]] = value


@st.composite
def mutated_scenarios(draw: st.DrawFn) -> dict[str, Any]:
    """A shipped scenario with one to three fields replaced by schema-valid values."""
    data = copy.deepcopy(SHIPPED[draw(st.sampled_from(BASES))])
    for path, node in draw(
        st.lists(st.sampled_from(FIELD_PATHS), min_size=1, max_size=3, unique_by=lambda x: x[0])
    ):
        _set(data, path, draw(from_node(node)))
    return data


def _is_number_list(node: dict[str, Any]) -> bool:
    node = _resolve(node)
    if node.get("type") == "array" and isinstance(node.get("items"), dict):
        return _is_number(node["items"]) or _is_number_list(node["items"])
    return any(_is_number_list(alt) for alt in _alternatives(node))


NUMBER_LIST_PATHS = [(p, node) for p, node in FIELD_PATHS if _is_number_list(node)]


@st.composite
def _with_an_extreme(draw: st.DrawFn, value: Any) -> Any:
    """``value`` (a list, maybe nested) with one number in it replaced by an extreme."""
    if not isinstance(value, list) or not value:
        return draw(EXTREMES)
    i = draw(st.integers(0, len(value) - 1))
    return [*value[:i], draw(_with_an_extreme(value[i])), *value[i + 1 :]]


@st.composite
def extreme_scenarios(draw: st.DrawFn) -> dict[str, Any]:
    """A shipped scenario with one number (alone or in a list) replaced by NaN, inf, a huge
    value or a wrong type."""
    data = copy.deepcopy(SHIPPED[draw(st.sampled_from(BASES))])
    if draw(st.booleans()):
        _set(data, draw(st.sampled_from(NUMBER_PATHS)), draw(EXTREMES))
    else:
        path, node = draw(st.sampled_from(NUMBER_LIST_PATHS))
        _set(data, path, draw(_with_an_extreme(draw(from_node(node)))))
    return data


scenario_mappings = st.one_of(from_node(SCHEMA), mutated_scenarios(), extreme_scenarios())

# --- random files ---------------------------------------------------------------------------------

yaml_scalars = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=20))
yaml_documents = st.recursive(
    yaml_scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.one_of(st.text(max_size=12), st.integers()), inner, max_size=4),
    ),
    max_leaves=12,
)


def _might_be_a_scenario(content: bytes) -> bool:
    """True for the rare random file that parses to a mapping of scenario sections (e.g. ``{}``)."""
    try:
        data = yaml.safe_load(content.decode("utf-8"))
    except (UnicodeDecodeError, yaml.YAMLError, RecursionError):
        return False
    return isinstance(data, dict) and {str(k) for k in data} <= TOP_KEYS


# Flow collections nested deeper than PyYAML's recursive composer can follow.
deeply_nested = st.builds(
    lambda n, key: (f"{key}: " + "[" * n + "]" * n).encode("utf-8"),
    st.integers(min_value=200, max_value=800),
    st.sampled_from(["obstacles", "corridor", "x"]),
)
random_files = st.one_of(
    st.binary(max_size=200),
    st.text(max_size=200).map(lambda t: t.encode("utf-8")),
    yaml_documents.map(lambda d: yaml.safe_dump(d, allow_unicode=True).encode("utf-8")),
    yaml_documents.map(lambda d: json.dumps(d).encode("utf-8")),
    deeply_nested,
)

# --- checks ---------------------------------------------------------------------------------------


def _fresh_dir(root: Path) -> Path:
    d = root / f"ex{next(_counter)}"
    d.mkdir()
    return d


def _main(args: list[str], capfd: pytest.CaptureFixture[str]) -> tuple[int, str, list[str]]:
    """Runs the CLI in-process: exit code, stderr, and the warnings it would print there."""
    capfd.readouterr()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code = main(args)
    _, err = capfd.readouterr()
    return code, err, [f"{w.category.__name__}: {w.message}" for w in caught]


def _one_line(code: int, err: str, path: Path, caught: list[str]) -> str:
    """The single stderr line of a refusal; it names the file."""
    assert code == 2, err
    assert "Traceback" not in err, err
    assert not caught, caught  # the console would print these to stderr as well
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert str(path) in lines[0], lines[0]
    return lines[0]


def _field_of(line: str, path: Path) -> str:
    """The field in ``agvsim: FILE[ (with --set)]: FIELD: reason``."""
    rest = line[line.index(str(path)) + len(str(path)) :]
    rest = re.sub(r"^ \(with [^)]*\)", "", rest)
    assert rest.startswith(": "), line
    return rest[2:].split(": ", 1)[0]


def _parts(field: str) -> list[str | int]:
    return [int(p) if p.isdigit() else p for p in re.findall(r"[^.\[\]]+", field)]


def _in_schema(parts: list[str | int], node: dict[str, Any]) -> bool:
    if not parts:
        return True
    node = _resolve(node)
    if any(_in_schema(parts, alt) for alt in _alternatives(node)):
        return True
    head, tail = parts[0], parts[1:]
    if isinstance(head, int):
        return isinstance(node.get("items"), dict) and _in_schema(tail, node["items"])
    return head in node.get("properties", {}) and _in_schema(tail, node["properties"][head])


def _in_data(parts: list[str | int], data: Any) -> bool:
    for part in parts:
        if isinstance(data, list) and isinstance(part, int) and part < len(data):
            data = data[part]
        elif isinstance(data, dict) and str(part) in {str(k) for k in data}:
            data = next(v for k, v in data.items() if str(k) == str(part))
        else:
            return False
    return True


def _assert_finite(value: Any, where: str) -> None:
    if isinstance(value, float):
        assert math.isfinite(value), where
    elif isinstance(value, dict):
        for k, v in value.items():
            _assert_finite(v, f"{where}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _assert_finite(v, f"{where}[{i}]")


def _assert_complete_run(out: Path) -> None:
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    _assert_finite(summary, "summary")
    assert summary["mujoco_warnings"] == {}, summary["mujoco_warnings"]  # e.g. unstable QACC
    assert 0.0 < summary["sim_time_s"] <= 1.0 + 1e-9
    with open(out / "trajectory.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert rows and list(rows[0]) == list(TRAJECTORY_COLUMNS)
    for i, row in enumerate(rows):
        for column, cell in row.items():
            value = cell.strip().lower()
            bad = ("nan",) if column.startswith("range_") else ("nan", "inf", "-inf")
            assert value not in bad, f"trajectory.csv row {i}, {column} = {cell}"
    # The resolved scenario is written next to the result and loads back as it was run.
    load_scenario(out / "scenario.resolved.yaml")


# --- properties -----------------------------------------------------------------------------------


def _check_scenario(data: dict[str, Any], tmp_path: Path, capfd: pytest.CaptureFixture) -> int:
    """Runs the mapping for a second: it completes cleanly, or is refused naming a field.

    Returns the exit code (0 or 2) once the run's outputs or the refusal have been checked.
    """
    work = _fresh_dir(tmp_path)
    path = work / "scenario.yaml"
    path.write_text(yaml.safe_dump(data, allow_unicode=True), encoding="utf-8")
    out = work / "out"
    code, err, caught = _main(
        ["run", str(path), "--sensor", "analytic", "--set", "duration_s=1", "--out", str(out)],
        capfd,
    )
    assert code in (0, 2), err
    event(f"exit {code}")
    if code == 2:
        field = _field_of(_one_line(code, err, path, caught), path)
        event(f"refused on {field.split('.')[0].split('[')[0]}")
        parts = _parts(field)
        assert parts and (_in_schema(parts, SCHEMA) or _in_data(parts, data)), err
        assert not (out / "summary.json").exists()
    else:
        assert "Traceback" not in err, err
        _assert_complete_run(out)
    return code


@pytest.fixture
def no_trajectory_plot(monkeypatch):
    """``trajectory.png`` as an empty file: drawing it is ~80 % of a fuzzed one-second run.

    The fast tier's fuzz checks the run and its data files; the slow tier's draws every plot,
    and tests/test_plots.py checks what the plot shows.
    """
    import agvsim.viz.plotting

    monkeypatch.setattr(
        agvsim.viz.plotting, "plot_trajectory", lambda scenario, result, path: path.write_bytes(b"")
    )


@pytest.mark.spread  # started first, beside the rest (tests/conftest.py)
@settings(FUZZ, max_examples=300)
@given(data=scenario_mappings)
def test_schema_scenarios_run_or_are_refused_by_field(data, tmp_path, capfd, no_trajectory_plot):
    assert _check_scenario(data, tmp_path, capfd) in (0, 2)


# The full tier's 2000 scenarios, in two shards of 1000 marked `spread`: `make test` starts them
# first, each in a worker of its own (tests/conftest.py), so that the rest of the suite runs
# beside them (one shard of 2000 was the suite's critical path, ~11 minutes). Hypothesis
# derandomises from each function's name and body: the same 1000 scenarios a shard every run.
@pytest.mark.slow
@pytest.mark.spread
@settings(FUZZ, max_examples=1000)
@given(data=scenario_mappings)
def test_many_schema_scenarios_run_or_are_refused_by_field(data, tmp_path, capfd):
    assert _check_scenario(data, tmp_path, capfd) in (0, 2)


@pytest.mark.slow
@pytest.mark.spread
@settings(FUZZ, max_examples=1000)
@given(data=scenario_mappings)
def test_many_more_schema_scenarios_run_or_are_refused_by_field(data, tmp_path, capfd):
    assert _check_scenario(data, tmp_path, capfd) in (0, 2)


@settings(FUZZ, max_examples=250)
@given(content=random_files)
def test_random_files_are_refused_in_one_line(content, tmp_path, capfd):
    assume(not _might_be_a_scenario(content))
    work = _fresh_dir(tmp_path)
    path = work / "random.yaml"
    path.write_bytes(content)
    out = work / "out"
    for args in (
        ["validate", str(path)],
        ["run", str(path), "--sensor", "analytic", "--set", "duration_s=1", "--out", str(out)],
    ):
        code, err, caught = _main(args, capfd)
        _one_line(code, err, path, caught)
        assert not out.exists()


def test_the_mutations_reach_every_field():
    assert {p[0] for p, _ in FIELD_PATHS} == TOP_KEYS
    assert ("camera", "effects", "noise_std") in {p for p, _ in FIELD_PATHS}
    assert ("agv", "start", "x_m") in NUMBER_PATHS
    assert ("control", "pid", "abc") in {p for p, _ in NUMBER_LIST_PATHS}
    assert ("corridor", "path", "waypoints_m") in {p for p, _ in NUMBER_LIST_PATHS}


def test_the_strategies_use_the_schema_the_cli_prints(tmp_path):
    out = tmp_path / "schema.json"
    assert main(["schema", "--out", str(out)]) == 0
    assert json.loads(out.read_text(encoding="utf-8")) == SCHEMA
