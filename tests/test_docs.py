"""The documentation: generated references that cover the code, citations that resolve, a README
a newcomer reads, and the benchmarks' table on the performance page."""

from __future__ import annotations

import argparse
import importlib.util
import re
import shutil
import subprocess
import sys
import typing

import pytest
import yaml
from pydantic import BaseModel, Field

from agvsim.cli import build_parser
from agvsim.scenario import Scenario

from .conftest import REPO

DOCS = REPO / "docs"


def _load(name: str, path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


hooks = _load("docs_hooks", DOCS / "hooks.py")
record = _load("bench_record", REPO / "benchmarks" / "record.py")


# --- citations of the architecture page ---------------------------------------------------------


def _anchors(markdown: str) -> set[str]:
    """The anchors of a page's headings: an explicit {#id}, else the toc extension's slug."""
    out = set()
    for line in markdown.splitlines():
        m = re.match(r"#+ (.*?)\s*(\{#([\w-]+)\})?\s*$", line)
        if m and not line.startswith("#!"):
            if m.group(3):
                out.add(m.group(3))
            else:
                slug = re.sub(r"[^\w\s-]", "", m.group(1).lower()).strip()
                out.add(re.sub(r"[\s]+", "-", slug))
    return out


CITING = ("agvsim", "tests", "docs", "scripts", "benchmarks", "examples", "models")


def _citing_files():
    files = [REPO / "README.md", REPO / "Makefile", REPO / "pyproject.toml"]
    for folder in CITING:
        for p in (REPO / folder).rglob("*"):
            if p.suffix in (".py", ".md", ".xml", ".yaml", ".sh") and "__pycache__" not in p.parts:
                files.append(p)
    return files


def test_every_citation_of_the_architecture_page_names_one_of_its_sections():
    anchors = _anchors((DOCS / "architecture.md").read_text(encoding="utf-8"))
    assert {
        "loop",
        "packages",
        "frames",
        "timing",
        "outputs",
        "exit-codes",
        "determinism",
    } <= anchors
    cited = {}
    for path in _citing_files():
        text = path.read_text(encoding="utf-8", errors="replace")
        for anchor in re.findall(r"architecture\.md#([\w-]+)", text):
            cited.setdefault(anchor, path.relative_to(REPO))
    assert len(cited) >= 5  # the code cites it
    missing = {a: str(p) for a, p in cited.items() if a not in anchors}
    assert missing == {}, f"no such section of docs/architecture.md: {missing}"


def test_the_architecture_check_catches_a_citation_of_a_missing_section():
    anchors = _anchors("# Page\n\n## Frames, units and signs {#frames}\n\n## Exit codes\n")
    assert anchors == {"page", "frames", "exit-codes"}
    assert "timing" not in anchors


def test_nothing_cites_the_brief_outside_the_project():
    offenders = [
        str(p.relative_to(REPO))
        for p in _citing_files()
        if re.search(r"DESIGN(\.md| §)", p.read_text(encoding="utf-8", errors="replace"))
        and p.name != "test_docs.py"
    ]
    assert offenders == []


# --- the scenario field reference ---------------------------------------------------------------


def _leaf_paths(model: type[BaseModel], prefix: str = "") -> list[str]:
    """Every field of the schema, found independently of the generator (any nesting)."""
    out = []
    for name, field in model.model_fields.items():
        out.append(prefix + name)
        stack = [field.annotation]
        while stack:
            tp = stack.pop()
            if isinstance(tp, type) and issubclass(tp, BaseModel):
                out += _leaf_paths(tp, f"{prefix}{name}.")
            elif typing.get_origin(tp) is list:
                for item in typing.get_args(tp):
                    for alt in typing.get_args(item) or (item,):
                        if isinstance(alt, type) and issubclass(alt, BaseModel):
                            out += _leaf_paths(alt, f"{prefix}{name}[].")
            else:
                stack += list(typing.get_args(tp))
    return out


def test_the_field_reference_lists_every_field_of_the_schema():
    rows = {r["path"]: r for r in hooks.field_rows()}
    expected = set(_leaf_paths(Scenario))
    assert len(expected) > 200
    assert expected <= set(rows), sorted(expected - set(rows))[:10]
    for path, row in rows.items():
        assert row["description"], f"{path} has no description"


def test_a_field_row_has_its_unit_default_bounds_and_description():
    rows = {r["path"]: r for r in hooks.field_rows()}
    speed = rows["control.base_speed_mps"]
    field = Scenario.model_fields["control"].annotation.model_fields["base_speed_mps"]
    assert (speed["unit"], speed["default"], speed["bounds"]) == ("m/s", "0.6", "≥ 0, ≤ 3")
    assert speed["description"] == field.description
    assert rows["faults[].kind"]["default"] == "required"
    assert "`lighting_dim`" in rows["faults[].kind"]["type"]
    assert rows["camera.fov_deg"]["unit"] == "°"
    assert (
        rows["camera.center_px"]["bounds"] == "2 items"
        and "null" in rows["camera.center_px"]["type"]
    )
    # A union inside a list: every alternative's fields are there, each with its own values.
    kinds = [
        r["default"] for r in hooks.field_rows() if r["path"] == "corridor.interference[].kind"
    ]
    assert kinds == ["`'window'`", "`'radiator'`", "`'fire_hydrant'`"]


def test_a_new_field_appears_in_the_reference_without_an_edit():
    class Inner(BaseModel):
        """An inner section."""

        depth_mm: float = Field(3.0, gt=0, le=9, description="How deep.")

    class Outer(BaseModel):
        """A section."""

        inner: Inner = Field(default_factory=Inner, description="Inside.")
        items: list[Inner] = Field(default_factory=list, description="Several.")

    rows = {r["path"]: r for r in hooks.field_rows(Outer)}
    assert rows["inner.depth_mm"] == {
        "path": "inner.depth_mm",
        "type": "float",
        "unit": "",  # mm is not a unit the names use yet: no unit rather than a wrong one
        "default": "3",
        "bounds": "> 0, ≤ 9",
        "description": "How deep.",
    }
    assert "items[].depth_mm" in rows


@pytest.mark.parametrize(
    ("name", "unit"),
    [("speed_mps", "m/s"), ("max_accel_mps2", "m/s²"), ("time_of_day_h", "h"), ("K1", "")],
)
def test_units_come_from_the_field_names(name, unit):
    assert hooks.unit_of(name) == unit


def test_the_scenario_page_asks_for_the_generated_reference():
    page = (DOCS / "scenarios.md").read_text(encoding="utf-8")
    generated = hooks.on_page_markdown(page)
    assert "<!-- generated:scenario-fields -->" in page
    assert "<!-- generated:" not in generated
    assert "| `base_speed_mps` | float | m/s | 0.6 | ≥ 0, ≤ 3 |" in generated


# --- the command-line reference ------------------------------------------------------------------


def _options(parser: argparse.ArgumentParser) -> set[str]:
    return {o for a in parser._actions for o in a.option_strings if o not in ("-h", "--help")}


def test_the_cli_reference_lists_every_command_and_option():
    text = hooks.cli_reference()
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert {"run", "sweep", "tune", "validate"} <= set(sub.choices)
    for name, command in sub.choices.items():
        i = text.index(f"### `agvsim {name}`")
        section = text[i : text.find("\n### ", i + 1)]
        for option in _options(command):
            assert f"`{option}`" in section, (name, option)
    assert "### `python -m agvsim.tools.rl train`" in text
    # The defaults and choices the parsers hold.
    run = text[text.index("### `agvsim run`") :]
    assert "| `--sensor` | `rendered`, `analytic`, `none` | `rendered` |" in run


def test_a_new_subcommand_appears_in_the_cli_reference(monkeypatch):
    def parser_with_a_new_command() -> argparse.ArgumentParser:
        parser = build_parser()
        (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        new = sub.add_parser("teleport", help="move the AGV somewhere else")
        new.add_argument("--rate", type=float, default=1.5, help="playback speed")
        return parser

    module = type(sys)("fake_cli")
    module.build = parser_with_a_new_command
    monkeypatch.setitem(sys.modules, "fake_cli", module)
    monkeypatch.setattr(hooks, "CLI_PARSERS", (("agvsim", "fake_cli:build"),))
    text = hooks.cli_reference()
    assert "### `agvsim teleport`" in text and "move the AGV somewhere else" in text
    assert "| `--rate` `RATE` |  | `1.5` | playback speed |" in text


# --- the site -------------------------------------------------------------------------------------


def _nav_pages(nav) -> list[str]:
    out = []
    for item in nav:
        for value in item.values() if isinstance(item, dict) else [item]:
            out += _nav_pages(value) if isinstance(value, list) else [value]
    return out


def test_every_page_is_in_the_nav_and_every_nav_entry_is_a_page():
    config = yaml.safe_load((REPO / "mkdocs.yml").read_text(encoding="utf-8"))
    nav = _nav_pages(config["nav"])
    pages = sorted(str(p.relative_to(DOCS)) for p in DOCS.glob("*.md"))
    assert sorted(nav) == pages


@pytest.mark.slow
@pytest.mark.skipif(
    shutil.which("mkdocs") is None and not (REPO / ".venv/bin/mkdocs").exists(),
    reason="needs the docs extra (make docs installs it)",
)
def test_the_site_builds_with_warnings_as_errors(tmp_path):
    mkdocs = shutil.which("mkdocs") or str(REPO / ".venv/bin/mkdocs")
    proc = subprocess.run(
        [mkdocs, "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    html = (tmp_path / "site" / "scenarios" / "index.html").read_text(encoding="utf-8")
    assert "base_speed_mps" in html and "generated:" not in html


# --- the README -----------------------------------------------------------------------------------


def test_the_readme_is_short_and_starts_with_the_two_commands():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    lines = text.splitlines()
    assert len(lines) <= 200
    first_block = text[text.index("```") : text.index("```", text.index("```") + 3)]
    assert "make run" in first_block and "make test" in first_block
    for image in re.findall(r"\]\((docs/[^)]+\.png)\)", text):
        assert (REPO / image).is_file(), image
    assert re.findall(r"\]\((docs/[^)]+\.png)\)", text), "the README shows its pictures"


# --- the benchmarks' table ------------------------------------------------------------------------


PAGE = """# Performance
<!-- bench:table -->
| benchmark | figures | measured |
|---|---|---|
| `sweep` | old | by hand |
<!-- /bench:table -->
<!-- bench:sweep -->
nothing yet
<!-- /bench:sweep -->
tail
"""


def test_a_benchmark_rewrites_its_row_and_its_output_block():
    output = "noise\n1 worker(s): 12 runs in 8.0 s = 90.0 /min\nspeed-up with 2 workers: 1.63x\n"
    text = record.update(PAGE, "sweep", output, ("1 worker", "speed-up"), "python bench_sweep.py")
    table = record.block(text, "table").splitlines()
    assert len(table) == 3 and table[2].startswith("| `sweep` | 1 worker(s): 12 runs")
    assert "<br>speed-up with 2 workers: 1.63x |" in table[2] and "noise" not in table[2]
    assert "old" not in text and "nothing yet" not in text and text.endswith("tail\n")
    assert "noise" in record.block(text, "sweep")
    again = record.update(text, "sweep", output, ("speed-up",), "python bench_sweep.py")
    assert len(record.block(again, "table").splitlines()) == 3  # replaced, not added


def test_a_missing_block_is_an_error():
    with pytest.raises(ValueError, match="bench:loop"):
        record.replace_block(PAGE, "loop", "x")


def test_every_benchmark_records_into_the_performance_page_and_make_bench_runs_it():
    page = (DOCS / "performance.md").read_text(encoding="utf-8")
    makefile = (REPO / "Makefile").read_text(encoding="utf-8")
    table = record.block(page, "table")
    benches = sorted((REPO / "benchmarks").glob("bench_*.py"))
    assert len(benches) >= 8
    for path in benches:
        name = path.stem.removeprefix("bench_")
        assert f'record.run("{name}", main,' in path.read_text(encoding="utf-8"), path.name
        assert f"| `{name}` |" in table, name
        record.block(page, name)  # its output block exists
        assert f"benchmarks/{path.name}" in makefile, path.name
