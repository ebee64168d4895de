"""The documentation's quick figures, measured again, so that the pages in docs/ cannot drift silently from the code.

Every test reads its figures from the page that quotes them (a user guide page, the service walk-through or the
benchmarks page, which benchmarks/docs_figures.sh keeps up to date): a table row or a sentence, found by the small
regex helpers below. Nothing here holds a copy of a figure, so when a page is rewritten these tests check the new
figures. A figure or a sentence that a test expects but cannot find fails that test, naming the page and what is
missing: a reworded page cannot switch a check off without anyone noticing.

Tolerance: a quoted figure must equal the measured value within 2 units of its last printed digit and within 1 %
of itself, whichever is tighter: 0.6666 means 0.6666 ± 0.0002, 1.74·10⁵ means (1.74 ± 0.02)·10⁵, ≈ 0.64 means
0.64 ± 0.0064, and an integer such as 1 means 1 ± 0.01. Superscript exponents (`·10⁵`, `·10⁻³`) are parsed. A blank
cell, or a `—`, says that the command printed no figure there, and then the measured value must be absent too.
Words (statuses, outcomes, changes, findings) and counts must be equal. Timings are never asserted.

Each figure is measured by the same computation as the command the page names next to it: the objectives
table by `benchmarks/objectives_benchmark.py`'s own `measure`, the advice table by `dse_engine.study` as
`dse advise` calls it, the comparison tables by `dse_engine.compare` with the options `dse compare` builds.
Each design is computed once (module fixtures, and the session fixture `paper_designs` of tests/conftest.py).
A failing test lists every quoted figure of its claim that differs, with the measured value next to it.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import pytest

from dse_cli.inputs import noise_value
from dse_cli.main import build_parser
from dse_engine import (
    ComparisonOptions,
    ComparisonResult,
    DesignOptions,
    DesignResult,
    EdgeChange,
    Gains,
    Problem,
    SensorChange,
    StudyDocument,
    analyze,
    compare,
    design,
    paper_problem,
    parse_problem,
    plan,
    problem_to_document,
    study,
)
from dse_engine.baselines.comparison import BUILT_IN  # the estimators `dse compare` adds after the designs it is given

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
sys.path.insert(0, str(ROOT / "benchmarks"))
import bursty_loss_example  # noqa: E402 (benchmarks/ is not a package)
import bursty_min_variance  # noqa: E402
import markov_program_example  # noqa: E402
import objectives_benchmark  # noqa: E402
from problems import hard_ring_problem  # noqa: E402

NOISE = {"process": 0.01, "measurement": 0.1}  # Σ_w = 0.01 I, Σ_i = 0.1, as every documented command here uses
COMPARISON_FLAGS = {"steps": 300, "runs": 100, "seed": 0}  # `dse compare ... --steps 300 --runs 100 --seed 0`
C4_PRIME = SensorChange(kind="add_sensor", node="4", row=[0, 1, 0, 0, 0])  # the paper's C4′: node 4 also senses x_2
EDGE_24 = EdgeChange(kind="add_edge", source="2", target="4")  # the paper's G_b: G_a plus 2→4

SUPERSCRIPTS = str.maketrans("⁰¹²³⁴⁵⁶⁷⁸⁹⁻⁺", "0123456789-+")
# A printed figure: 0.6666, 11.46, 1, 1.74·10⁵, 1.2·10⁻³.
FIGURE = r"[-−]?\d+(?:\.\d+)?(?:·10[⁻⁺]?[⁰¹²³⁴⁵⁶⁷⁸⁹]+)?"
FIGURE_PARTS = re.compile(
    r"(?P<sign>[-−]?)(?P<whole>\d+)(?:\.(?P<decimals>\d+))?(?:·10(?P<exponent>[⁻⁺]?[⁰¹²³⁴⁵⁶⁷⁸⁹]+))?"
)
NO_FIGURE = ("", "—")


# --- reading the pages -------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Section:
    """A section of a documentation page: the page (relative to docs/) and the title of its heading."""

    page: str
    title: str

    def __str__(self) -> str:
        return f'docs/{self.page} "{self.title}"'


@cache
def page_lines(page: str) -> tuple[str, ...]:
    path = DOCS / page
    if not path.exists():
        pytest.fail(f"docs/{page} does not exist")
    return tuple(path.read_text(encoding="utf-8").splitlines())


def _headings(page: str) -> list[tuple[int, int, str]]:
    """(line index, level, title) of every Markdown heading outside fenced code (where `# ...` is a comment)."""
    headings, fenced = [], False
    for index, line in enumerate(page_lines(page)):
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced and (match := re.match(r"(#{1,6}) (.+?)\s*$", line)):
            headings.append((index, len(match[1]), match[2]))
    return headings


def docs_section(section: Section) -> str:
    """The text of the section with this heading, down to the next heading of the same or a higher level."""
    lines = page_lines(section.page)
    headings = _headings(section.page)
    for k, (start, level, heading) in enumerate(headings):
        if heading == section.title:
            end = next((i for i, lvl, _ in headings[k + 1 :] if lvl <= level), len(lines))
            return "\n".join(lines[start + 1 : end])
    pytest.fail(f"docs/{section.page} has no section titled {section.title!r}")


def as_prose(text: str) -> str:
    """Text with every run of whitespace (line breaks included) made one space, for sentences across lines."""
    return re.sub(r"\s+", " ", text)


def find_sentence(text: str, pattern: str, what: str) -> re.Match[str]:
    """The first match of ``pattern`` in ``text`` taken as prose; fails naming ``what`` when there is none."""
    match = re.search(pattern, as_prose(text))
    if match is None:
        pytest.fail(f"the documentation no longer says {what} (looked for the pattern {pattern!r})")
    return match


def _cells(line: str) -> list[str]:
    return [cell.strip() for cell in line.strip().strip("|").split("|")]


@dataclass(frozen=True)
class Table:
    """A Markdown table: its header cells and its rows, each row a dict from header cell to cell."""

    what: str
    header: tuple[str, ...]
    rows: tuple[dict[str, str], ...]

    def row(self, wanted: dict[str, str]) -> dict[str, str]:
        """The one row whose cells equal ``wanted`` (header cell → text); fails naming the row when absent."""
        missing = [name for name in wanted if name not in self.header]
        if missing:
            pytest.fail(f"{self.what} has no column {missing} (its header: {' | '.join(self.header)})")
        found = [row for row in self.rows if all(row[name] == text for name, text in wanted.items())]
        if len(found) != 1:
            described = ", ".join(f"{name} = {text!r}" for name, text in wanted.items())
            pytest.fail(f"{self.what} has {len(found)} rows with {described}, expected exactly one")
        return found[0]

    def column(self, row: dict[str, str], name: str) -> str:
        if name not in row:
            pytest.fail(f"{self.what} has no column {name!r} (its header: {' | '.join(self.header)})")
        return row[name]


def table_after(text: str, anchor: str, what: str) -> Table:
    """The first Markdown table in ``text`` after the first line that contains ``anchor``."""
    lines = text.splitlines()
    start = next((k for k, line in enumerate(lines) if anchor in line), None)
    if start is None:
        pytest.fail(f"the documentation no longer has {what}: no line contains {anchor!r}")
    body = lines[start:]
    first = next((k for k, line in enumerate(body) if line.startswith("|")), None)
    if first is None or first + 1 >= len(body) or not re.fullmatch(r"\|(\s*:?-+:?\s*\|)+", body[first + 1].strip()):
        pytest.fail(f"the documentation no longer has {what}: no Markdown table after {anchor!r}")
    header = tuple(_cells(body[first]))
    rows = []
    for line in body[first + 2 :]:
        if not line.startswith("|"):
            break
        cells = _cells(line)
        if len(cells) != len(header):
            pytest.fail(f"{what}: the row {line!r} has {len(cells)} cells, the header {len(header)}")
        rows.append(dict(zip(header, cells, strict=True)))
    return Table(what, header, tuple(rows))


# --- figures and their tolerance ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Figure:
    """A number as a page prints it: its value and the size of one unit of its last printed digit."""

    text: str
    value: float
    unit: float

    @property
    def tolerance(self) -> float:
        # 1 % caps the allowance of figures printed with few digits: a "1" admits 0.99–1.01, not −1 to 3
        return min(2 * self.unit, 0.01 * abs(self.value))

    def admits(self, measured: float) -> bool:
        # The 1e-9 absorbs the binary rounding of the decimal bounds, so that 0.6668 admits 0.6666 + 0.0002.
        return abs(measured - self.value) <= self.tolerance * (1 + 1e-9)


def parse_figure(text: str) -> Figure:
    """``0.6666`` → 0.6666 ± one unit of 10⁻⁴; ``1.74·10⁵`` → 1.74·10⁵ ± one unit of 10³."""
    match = FIGURE_PARTS.fullmatch(text)
    if match is None:
        pytest.fail(f"the quoted figure {text!r} is not a number of the form 0.6666, 11.46 or 1.74·10⁵")
    decimals = match["decimals"] or ""
    exponent = int(match["exponent"].translate(SUPERSCRIPTS)) if match["exponent"] else 0
    mantissa = float(f"{match['whole']}.{decimals}" if decimals else match["whole"])
    sign = -1.0 if match["sign"] else 1.0
    return Figure(text, sign * mantissa * 10.0**exponent, 10.0 ** (exponent - len(decimals)))


def shown(value: Any) -> str:
    return "none" if value is None else f"{value:.6g}" if isinstance(value, float) else repr(value)


class Discrepancies:
    """Quoted figures and words of one claim that differ from the measured ones, all reported at once."""

    def __init__(self, claim: str) -> None:
        self.claim = claim
        self.found: list[str] = []

    def figure(self, what: str, quoted: str, measured: float | None) -> None:
        """A printed figure (or a blank / `—` cell: no figure) against the measured value."""
        if quoted in NO_FIGURE:
            if measured is not None:
                self.found.append(f"{what}: the docs print no figure, measured {shown(measured)}")
            return
        figure = parse_figure(quoted)
        if measured is None:
            self.found.append(f"{what}: the docs {quoted}, measured none")
        elif not figure.admits(measured):
            self.found.append(
                f"{what}: the docs {quoted}, measured {shown(measured)} (tolerance ±{figure.tolerance:.2g})"
            )

    def equal(self, what: str, quoted: Any, measured: Any) -> None:
        if quoted != measured:
            self.found.append(f"{what}: the docs {shown(quoted)}, measured {shown(measured)}")

    def assert_none(self) -> None:
        if self.found:
            pytest.fail(f"{self.claim}: the documentation differs from what was measured:\n" + "\n".join(self.found))


def verified_spectral_radius(result: DesignResult) -> float | None:
    """ρ(S) as the independent verification computed it, the figure `dse design` and `dse example` print."""
    return result.verification.spectral_radius if result.verification is not None else None


# --- 1. the objectives table -------------------------------------------------------------------------------------

OBJECTIVES_SECTION = Section("benchmarks.md", "Design objectives")
PAPER_EXAMPLE_SECTION = Section("guide/paper-example.md", "The paper's example")
CASE_OF_LABEL = {"G_b": "gb", "G_a + C4′": "ga_c4prime", "G_a": "ga"}  # the table's case → the benchmark's case


@pytest.fixture(scope="module")
def objectives_benchmark_row() -> Callable[[str, str], dict[str, Any]]:
    """`objectives_benchmark.py`'s measurement of a paper case under a design, keyed by (case, design); once each."""
    rows: dict[tuple[str, str], dict[str, Any]] = {}

    def get(case: str, design_name: str) -> dict[str, Any]:
        if (case, design_name) not in rows:
            rows[case, design_name] = objectives_benchmark.measure(
                {"kind": "paper", "case": case, "design": design_name}
            )
        return rows[case, design_name]

    return get


def objectives_table() -> Table:
    section = docs_section(OBJECTIVES_SECTION)
    return table_after(section, "objectives_benchmark.py", "the objectives benchmark's table")


@pytest.mark.parametrize(
    ("case_label", "design_name"),
    [
        ("G_b", "default"),
        pytest.param("G_b", "fastest", marks=pytest.mark.slow),
        ("G_b", "min_variance"),
        pytest.param("G_a + C4′", "fastest", marks=pytest.mark.slow),
        ("G_a + C4′", "default"),
        ("G_a + C4′", "min_variance"),
        ("G_a", "default"),
        ("G_a", "min_variance"),
        pytest.param("G_a", "fastest", marks=pytest.mark.slow),
    ],
)
def test_objectives_table_row_of_a_paper_case(objectives_benchmark_row, case_label, design_name):
    """docs/benchmarks.md "Design objectives": the row `| <case> | 25 | <design> | λ | ρ(S) | exact MSE | … | s |`.

    Produced by `PYTHONPATH=. python benchmarks/objectives_benchmark.py`, whose `measure` this test calls for the
    same case and design (Σ_w = 0.01 I, Σ_i = 0.1 I). Checks certified λ, ρ(S), exact MSE and MSE bound; not the
    seconds, and not the Algorithm 1 rows (minutes each).
    """
    table = objectives_table()
    row = table.row({"case": case_label, "N·n_x": "25", "design": design_name})
    measured = objectives_benchmark_row(CASE_OF_LABEL[case_label], design_name)
    found = Discrepancies(f"objectives table, {case_label} {design_name}")
    found.equal("outcome", "feasible", measured["outcome"])  # the table prints figures only for verified gains
    found.equal("N·n_x", int(row["N·n_x"]), measured["stacked_states"])
    found.figure("certified λ", table.column(row, "certified λ"), measured["rate_bound"])
    found.figure("ρ(S)", table.column(row, "ρ(S)"), measured["spectral_radius"])
    found.figure("exact MSE", table.column(row, "exact MSE"), measured["mse"])
    found.figure("MSE bound", table.column(row, "MSE bound"), measured["mse_bound"])
    found.assert_none()


# --- the paper's example: ρ(S) of the default designs ------------------------------------------------------------


def test_paper_example_gb_and_c4prime_default_start_spectral_radius(paper_designs):
    """docs/guide/paper-example.md: "G_b and G_a with C4′: … From the default (block-diagonal) start, ρ(S) ≈ 0.667".

    Produced by `dse example paper` (default options): the verified ρ(S) of each case's design.
    """
    section = docs_section(PAPER_EXAMPLE_SECTION)
    sentence = find_sentence(
        section,
        rf"G_b and G_a with C4′: verified gains with either start\. From the default \(block-diagonal\) start,"
        rf" ρ\(S\) ≈ (?P<rho>{FIGURE})",
        "the ρ(S) ≈ … of G_b and G_a with C4′ from the default start",
    )
    found = Discrepancies("the paper's example, default start")
    for case in ("gb", "ga_c4prime"):
        _, result = paper_designs(case)
        found.equal(f"{case} outcome", "feasible", result.outcome.value)
        found.figure(f"{case} ρ(S)", sentence["rho"], verified_spectral_radius(result))
    found.assert_none()


def test_paper_example_ga_block_diagonal_spectral_radius(paper_designs):
    """docs/guide/paper-example.md: on G_a "the block-diagonal design finds verified ones with ρ(S) ≈ 0.66".

    Produced by `dse example paper --case ga` (default options: the block-diagonal design).
    """
    section = docs_section(PAPER_EXAMPLE_SECTION)
    sentence = find_sentence(
        section,
        rf"the block-diagonal design finds verified ones with ρ\(S\) ≈ (?P<rho>{FIGURE})",
        "the ρ(S) ≈ … of the block-diagonal design on G_a",
    )
    _, result = paper_designs("ga")
    found = Discrepancies("the paper's example, G_a")
    found.equal("outcome", "feasible", result.outcome.value)
    found.figure("ρ(S)", sentence["rho"], verified_spectral_radius(result))
    found.assert_none()


# --- 2. the G_a advice ranking -----------------------------------------------------------------------------------

ADVICE_SECTION = Section("guide/studies.md", "Studies: which edge or sensor to add, and which may go")
ADVICE_FLAG = "0.01,0.1"  # `--noise PROCESS,MEASUREMENT`, read as `dse advise` reads it
ADVICE_NOISE = noise_value(ADVICE_FLAG)
ADVICE_COMMAND = f"dse advise paper_ga.json --changes add-edge,add-sensor --noise {ADVICE_FLAG} --workers 1"
PAPER_CHANGES = {"the paper's C4′": C4_PRIME, "the paper's G_b": EDGE_24}  # the notes marking their rows


def without_note(cell: str) -> str:
    """A change cell without its note in parentheses: 'edge 2→4 (the paper's G_b)' → 'edge 2→4'."""
    return re.sub(r"\s*\([^)]*\)$", "", cell)


@pytest.fixture(scope="module")
def ga_advice() -> StudyDocument:
    """`dse advise paper_ga.json --changes add-edge,add-sensor --noise … --workers 1`: the study that command runs.

    In this process, as `--workers 1` runs it: on the loaded 2-core machine this took 27 s against 35 s for a pool
    of 2 (whose workers each import the solver stack first), with a bit-for-bit identical ranking and summary.
    """
    problem = paper_problem("ga").with_options(DesignOptions(noise=ADVICE_NOISE))
    return study(problem, ["add_edge", "add_sensor"], "feasible", workers=1)


def docs_wording(change: EdgeChange | SensorChange) -> str:
    """How the advice table of docs/guide/studies.md names a change: 'edge 1→4', 'node 4 also senses x_1'."""
    if isinstance(change, EdgeChange) and change.kind == "add_edge":
        return f"edge {change.source}→{change.target}"
    if isinstance(change, SensorChange) and change.kind == "add_sensor":
        sensed = [k for k, value in enumerate(change.row) if value != 0]
        if len(sensed) == 1 and change.row[sensed[0]] == 1:
            return f"node {change.node} also senses x_{sensed[0] + 1}"
    return repr(change.model_dump())  # no wording in the docs: it can only differ


def advice_table() -> Table:
    return table_after(docs_section(ADVICE_SECTION), ADVICE_COMMAND, "the G_a advice table")


@pytest.mark.slow
def test_ga_advice_ranking_table(ga_advice):
    """docs/guide/studies.md: the table `| rank | change | outcome | information floor | ρ(S) |`
    of the G_a study with noise.

    Produced by `dse advise paper_ga.json --changes add-edge,add-sensor --noise … --workers 1`. Checks every row the
    page shows, and that it shows ranks 1 to 5, the paper's C4′ and G_b and the base problem: each change at its
    rank, its outcome, information floor and ρ(S); the base's outcome, information floor and ρ(S).
    """
    table = advice_table()
    assert ga_advice.base is not None, "the study designs its base problem"
    found = Discrepancies("the G_a advice table")
    ranked = [row for row in table.rows if row["rank"] != "—"]
    ranks = [int(row["rank"]) for row in ranked]
    if not set(range(1, 6)) <= set(ranks):
        pytest.fail(f"the G_a advice table should show ranks 1 to 5, it shows {ranks}")
    for note, paper_change in PAPER_CHANGES.items():
        marked = [row for row in ranked if row["change"].endswith(f"({note})")]
        if len(marked) != 1:
            pytest.fail(f"the G_a advice table should have one row marked ({note}), it has {len(marked)}")
        found.equal(f"the row marked ({note})", without_note(marked[0]["change"]), docs_wording(paper_change))
    for row in ranked:
        rank = int(row["rank"])
        if rank > len(ga_advice.results):
            found.equal(f"rank {rank} change", row["change"], None)  # the study has fewer candidates
            continue
        measured = ga_advice.results[rank - 1]
        found.equal(f"rank {rank} change", without_note(row["change"]), docs_wording(measured.change))
        found.equal(f"rank {rank} outcome", row["outcome"], measured.outcome.value)
        found.figure(
            f"rank {rank} information floor", table.column(row, "information floor"), measured.floors.information_floor
        )
        found.figure(f"rank {rank} ρ(S)", table.column(row, "ρ(S)"), measured.spectral_radius)
    base = table.row({"rank": "—"})
    found.equal("base row", without_note(base["change"]), "base problem")
    found.equal("base outcome", base["outcome"], ga_advice.base.outcome.value)
    found.figure(
        "base information floor", table.column(base, "information floor"), ga_advice.base.floors.information_floor
    )
    found.figure("base ρ(S)", table.column(base, "ρ(S)"), ga_advice.base.spectral_radius)
    found.assert_none()


def figures_and_words(sentence: str) -> tuple[str, list[str]]:
    """A sentence's words with each decimal figure replaced by `#`, and those figures in order."""
    decimal = r"\d+\.\d+(?:·10[⁻⁺]?[⁰¹²³⁴⁵⁶⁷⁸⁹]+)?"
    return re.sub(decimal, "#", sentence), re.findall(decimal, sentence)


@pytest.mark.slow
def test_ga_advice_summary_sentence(ga_advice):
    """docs/guide/studies.md: `Summary: "Adding a sensor of … lowers the information floor …"`.

    Produced by `dse advise paper_ga.json --changes add-edge,add-sensor --noise … --workers 1` (its last line, the
    study's `summary`). The words and counts must be the same; each decimal figure within the tolerance.
    """
    quoted = find_sentence(docs_section(ADVICE_SECTION), r'Summary: "(?P<summary>[^"]+)"', 'the study\'s "Summary:"')
    quoted_words, quoted_figures = figures_and_words(quoted["summary"])
    measured_words, measured_figures = figures_and_words(ga_advice.summary)
    found = Discrepancies("the G_a study's summary")
    found.equal("summary (figures as #)", quoted_words, measured_words)
    if len(quoted_figures) == len(measured_figures):
        for k, (figure, measured) in enumerate(zip(quoted_figures, measured_figures, strict=True)):
            found.figure(f"summary figure {k + 1}", figure, parse_figure(measured).value)
    found.assert_none()


# --- 3. the comparisons with the Kalman baselines ----------------------------------------------------------------

NOISE_SECTION = Section("guide/simulations.md", "Simulations, noise and the Kalman baselines")
STATUS_CELL = re.compile(r"(?P<status>ok|not applicable|diverged)(?: at step (?P<step>\d+))?(?: \(.*\))?")
ESTIMATOR_CELL = re.compile(rf"(?P<name>[\w:]+)(?: \((?:[^()]*, )?ρ\(S\) = (?P<rho>{FIGURE})\))?")


def comparison_options() -> ComparisonOptions:
    """The options `dse compare --noise '{"process": 0.01, "measurement": 0.1}' --steps 300 --runs 100 --seed 0`."""
    return ComparisonOptions.model_validate({"noise": NOISE, "consensus_gain": None, **COMPARISON_FLAGS})


def check_comparison_table(
    table: Table, comparison: ComparisonResult, found: Discrepancies, spectral_radius: dict[str, float | None]
) -> None:
    """A row for every estimator compared, each with its status, mean MSE, × centralised and any ρ(S) it quotes."""
    names = {match["name"] for row in table.rows if (match := ESTIMATOR_CELL.fullmatch(row.get("estimator", "")))}
    if missing := [name for name in comparison.estimators if name not in names]:
        pytest.fail(f"{table.what} has no row for {missing}")
    summary = {row.estimator: row for row in comparison.summary}
    for row in table.rows:
        label = table.column(row, "estimator")
        estimator = ESTIMATOR_CELL.fullmatch(label)
        if estimator is None or estimator["name"] not in comparison.estimators:
            found.equal(f"estimator {label!r}", label, f"one of {sorted(comparison.estimators)}")
            continue
        name = estimator["name"]
        measured = comparison.estimators[name]
        status = STATUS_CELL.fullmatch(table.column(row, "status"))
        if status is None:
            pytest.fail(f"{table.what}: the status {row['status']!r} of {name} is not ok / not applicable / diverged")
        found.equal(f"{name} status", status["status"].replace(" ", "_"), measured.status)
        if status["step"] is not None:
            found.equal(f"{name} diverged at step", int(status["step"]), measured.diverged_at)
        found.figure(f"{name} mean MSE", table.column(row, "mean MSE over nodes"), summary[name].mean_mse)
        found.figure(f"{name} × centralised", table.column(row, "× centralised"), summary[name].ratio_to_centralized)
        if estimator["rho"] is not None:
            found.figure(f"{name} ρ(S)", estimator["rho"], spectral_radius.get(name))


def gains_as_dse_compare_reads_them(problem: Problem, result: DesignResult) -> Gains:
    """The gains of a RESULT.json as `dse compare` loads them (`dse_cli.inputs.load_gains`)."""
    assert result.gains is not None, f"the design has no gains: {result.outcome.value}: {result.message}"
    return DesignResult.model_validate_json(json.dumps(result.to_document())).gains.to_gains(problem)


def test_gb_comparison_with_the_kalman_baselines(paper_designs):
    """docs/guide/simulations.md: the G_b table `| estimator | status | mean MSE … |`.

    Produced by `dse design paper_gb.json -q -o gb.json` and `dse compare paper_gb.json gb.json --noise
    '{"process": 0.01, "measurement": 0.1}' --steps 300 --runs 100 --seed 0`. Also the ρ(S) in the sentence above
    the table ("G_b with the default design (ρ(S) = …)").
    """
    section = docs_section(NOISE_SECTION)
    anchor = "G_b with the default design"
    sentence = find_sentence(section, rf"{anchor} \(ρ\(S\) = (?P<rho>{FIGURE})\)", "the ρ(S) of G_b's default design")
    table = table_after(section, anchor, "the G_b comparison table")
    problem, result = paper_designs("gb")
    comparison = compare(problem, {"design": gains_as_dse_compare_reads_them(problem, result)}, comparison_options())
    found = Discrepancies("the G_b comparison")
    rho = verified_spectral_radius(result)
    found.figure("ρ(S) of the default design", sentence["rho"], rho)
    check_comparison_table(table, comparison, found, {"design": rho})
    found.assert_none()


@pytest.fixture(scope="module")
def hard_ring_comparison() -> tuple[ComparisonResult, dict[str, float | None]]:
    """`dse compare hard_ring_0.json default.json fastest.json …` and the verified ρ(S) of its two designs.

    hard_ring_0.json is `python benchmarks/problems.py hard-ring 0` (the problem document, read back);
    default.json and fastest.json are `dse design hard_ring_0.json -q [--objective fastest]`.
    """
    problem = parse_problem(json.loads(json.dumps(problem_to_document(hard_ring_problem(0)))))
    fastest_options = problem.options.model_validate({**problem.options.model_dump(), "objective": "fastest"})
    designs = {"design": design(problem), "design:fastest": design(problem.with_options(fastest_options))}
    gain_sets = {name: gains_as_dse_compare_reads_them(problem, result) for name, result in designs.items()}
    options = comparison_options().model_copy(update={"estimators": [*gain_sets, *BUILT_IN]})
    rho = {name: verified_spectral_radius(result) for name, result in designs.items()}
    return compare(problem, gain_sets, options), rho


@pytest.mark.slow
def test_hard_ring_comparison_default_and_fastest(hard_ring_comparison):
    """docs/guide/simulations.md: the hard-ring table and its `ρ(S) = …` labels.

    Produced by `dse compare hard_ring_0.json default.json fastest.json --noise '{"process": 0.01, "measurement":
    0.1}' --steps 300 --runs 100 --seed 0` on `hard_ring_problem(0)` of benchmarks/problems.py, with its default
    and `fastest` designs.
    """
    comparison, spectral_radius = hard_ring_comparison
    table = table_after(docs_section(NOISE_SECTION), "One ring of the hard family", "the hard-ring comparison table")
    found = Discrepancies("the hard-ring comparison")
    check_comparison_table(table, comparison, found, spectral_radius)
    found.assert_none()


# --- 4. the analysis findings ------------------------------------------------------------------------------------

HTTP_SECTION = Section("service/walkthrough.md", "Walk-through: the paper's example over HTTP")


def test_http_walkthrough_analysis_of_gb():
    """docs/service/walkthrough.md, step 1: the analysis of G_b (`POST /analyses`, `dse_engine.analyze`).

    The comment under `# 1. analysis` quotes "jointly_detectable", "marginally_jointly_detectable" (every node's
    sensor is needed), "redundant_edges" and says the findings say the same.
    """
    section = docs_section(HTTP_SECTION)
    step = find_sentence(section, r"# 1\. analysis.*?# 2\.", "step 1 of the walk-through (# 1. analysis … # 2.)")[0]
    report = analyze(paper_problem("gb")).to_dict()
    found = Discrepancies("the walk-through's analysis of G_b")
    for key in ("jointly_detectable", "marginally_jointly_detectable"):
        flag = find_sentence(step, rf'"{key}":(?P<flag>true|false)', f'"{key}" in step 1')
        found.equal(key, flag["flag"] == "true", report[key])
    edges = find_sentence(step, r'"redundant_edges":(?P<edges>\[[^\]]*\])', '"redundant_edges" in step 1')
    found.equal("redundant_edges", json.loads(edges["edges"]), report["redundant_edges"])
    if "every node's sensor is needed" in as_prose(step):
        essential = {node: facts["essential"] for node, facts in report["nodes"].items()}
        found.equal("every node essential", True, all(essential.values()))
    if 'the same in "findings"' in as_prose(step):
        findings = " ".join(report["findings"])
        for edge in json.loads(edges["edges"]):
            found.equal(
                f"findings name edge {edge['source']}→{edge['target']}",
                True,
                f"edge {edge['source']}→{edge['target']}" in findings,
            )
        marginal = "Assumption 1 (marginal joint detectability) holds" in findings
        found.equal("findings: Assumption 1 holds", report["marginally_jointly_detectable"], marginal)
    found.assert_none()


def test_http_walkthrough_spectral_radius_of_gb(paper_designs):
    """docs/service/walkthrough.md, steps 2 and 3 and the .mat: every ρ(S) it quotes for the design of G_b
    ("ρ(S) = …" in the design's message, "spectral_radius …" of the gains, "max(abs(eig(S))) … # …")
    is the verified ρ(S) that the CLI, the service and the Octave client print."""
    section = docs_section(HTTP_SECTION)
    quoted = [
        *re.findall(rf"ρ\(S\) [=≈] ({FIGURE})", section),
        *re.findall(rf"spectral_radius ({FIGURE})", section),
        *re.findall(rf"# ({FIGURE})… < 1", section),
    ]
    assert len(quoted) >= 3, f"docs/service/walkthrough.md quotes ρ(S) of G_b {len(quoted)} times, expected 3 or more"
    _, result = paper_designs("gb")
    found = Discrepancies("the walk-through's ρ(S) of G_b")
    for text in quoted:
        found.figure("ρ(S)", text, verified_spectral_radius(result))
    found.assert_none()


def test_only_the_benchmarks_page_counts_the_tests():
    """A count of the tests drifts with every commit: only the benchmarks page states one, as a measurement."""
    pages = [ROOT / "README.md", *(path for path in DOCS.rglob("*.md") if path.name != "benchmarks.md")]
    counting = [str(path.relative_to(ROOT)) for path in pages if re.search(r"\b\d[\d,]* tests\b", path.read_text())]
    assert not counting, f"these pages state a number of tests: {counting}"


def test_paper_example_analysis_bullets():
    """docs/guide/paper-example.md: the first two bullets, from `dse example paper` (`dse_engine.analyze`).

    "the example is marginally jointly detectable; with C4′ it is not (node 2 becomes dispensable)" and
    "G_a is a minimal strong digraph; G_b is not (2→4 is its one redundant edge)".
    """
    section = docs_section(PAPER_EXAMPLE_SECTION)
    detectability = find_sentence(
        section,
        r"the example is (?P<base_not>not )?marginally jointly detectable; with C4′ it is (?P<c4_not>not )?"
        r"\(node (?P<spare>\w+) becomes dispensable\)",
        "whether the example and C4′ are marginally jointly detectable",
    )
    graphs = find_sentence(
        section,
        r"G_a is (?P<ga_not>not )?a minimal strong digraph; G_b is (?P<gb_not>not )?"
        r"\((?P<source>\w+)→(?P<target>\w+) is its one redundant edge\)",
        "whether G_a and G_b are minimal strong digraphs",
    )
    reports = {case: analyze(paper_problem(case)).to_dict() for case in ("ga", "gb", "ga_c4prime")}
    found = Discrepancies("the paper's example, analysis")
    for case in ("ga", "gb"):  # "the example": the paper's sensors, on either graph
        found.equal(
            f"{case} marginally jointly detectable",
            detectability["base_not"] is None,
            reports[case]["marginally_jointly_detectable"],
        )
    c4 = reports["ga_c4prime"]
    found.equal(
        "C4′ marginally jointly detectable", detectability["c4_not"] is None, c4["marginally_jointly_detectable"]
    )
    found.equal(
        "C4′ dispensable nodes",
        [detectability["spare"]],
        [node for node, facts in c4["nodes"].items() if not facts["essential"]],
    )
    found.equal("G_a minimal strong digraph", graphs["ga_not"] is None, reports["ga"]["minimal_strong_digraph"])
    found.equal("G_b minimal strong digraph", graphs["gb_not"] is None, reports["gb"]["minimal_strong_digraph"])
    found.equal(
        "G_b redundant edges",
        [{"source": graphs["source"], "target": graphs["target"]}],
        reports["gb"]["redundant_edges"],
    )
    found.assert_none()


# --- 5. the plan of G_b ------------------------------------------------------------------------------------------

PLAN_SECTION = Section("guide/plan.md", "The plan: which programs a design runs")


def text_block_after(text: str, anchor: str, what: str) -> str:
    """The content of the first ```text block in ``text`` after the first line that contains ``anchor``."""
    lines = text.splitlines()
    start = next((k for k, line in enumerate(lines) if anchor in line), None)
    if start is None:
        pytest.fail(f"the documentation no longer has {what}: no line contains {anchor!r}")
    opening = next((k for k in range(start, len(lines)) if lines[k].strip() == "```text"), None)
    if opening is None:
        pytest.fail(f"the documentation no longer has {what}: no ```text block after {anchor!r}")
    closing = next((k for k in range(opening + 1, len(lines)) if lines[k].strip() == "```"), len(lines))
    return "\n".join(lines[opening + 1 : closing])


def test_plan_of_gb_is_what_plan_prints(paper_designs):
    """docs/guide/plan.md: the output of `dse design scratch/paper_gb.json --plan`, and "its history has one row".

    `dse design --plan` prints `plan(problem).to_text()`; the page's block must be that text, line for line. The
    default design of G_b must then be solved by the plan's first rung, in one history row.
    """
    section = docs_section(PLAN_SECTION)
    quoted = text_block_after(section, "dse design scratch/paper_gb.json --plan", "the plan of G_b")
    measured = plan(paper_problem("gb")).to_text()
    found = Discrepancies("the plan of G_b")
    quoted_lines, measured_lines = quoted.strip().splitlines(), measured.strip().splitlines()
    for k in range(max(len(quoted_lines), len(measured_lines))):
        line = quoted_lines[k] if k < len(quoted_lines) else None
        found.equal(f"plan line {k + 1}", line, measured_lines[k] if k < len(measured_lines) else None)
    find_sentence(section, r"its history has one row", "that G_b's default design is one history row")
    _, result = paper_designs("gb")
    found.equal("G_b history rows", 1, len(result.history))
    first = plan(paper_problem("gb")).rungs[0].program
    found.equal("G_b's row is the first rung", str(first), str(result.history[0].program))
    found.assert_none()


BURSTY_SECTION = Section("guide/lost-messages.md", "Worked example")


def test_bursty_loss_worked_example():
    """docs/guide/lost-messages.md "Worked example": the default design's MSE without loss, under bursty and under
    independent loss at the same mean rate, with both spectral radii and their ratio.

    Produced by `PYTHONPATH=. python benchmarks/bursty_loss_example.py`, whose `example` this test calls.
    """
    sentence = find_sentence(
        docs_section(BURSTY_SECTION),
        rf"total steady-state MSE is (?P<lossless>{FIGURE}) without loss\. With a = 0\.03 and b = 0\.3 on every edge"
        rf" \(mean loss 1/11 ≈ 9\.1 % in bursts of 3\.3\) it is (?P<bursty>{FIGURE}) \(ρ (?P<bursty_rho>{FIGURE})\),"
        rf" against (?P<independent>{FIGURE}) \(ρ (?P<independent_rho>{FIGURE})\) for independent loss at the same"
        rf" mean rate: bursts cost (?P<ratio>{FIGURE}) times as much",
        "the worked example of bursty loss",
    )
    measured = bursty_loss_example.example()
    found = Discrepancies("the worked example of bursty loss")
    found.figure("MSE without loss", sentence["lossless"], measured["lossless_mse"])
    found.figure("MSE with bursty loss", sentence["bursty"], measured["bursty_mse"])
    found.figure("its ρ", sentence["bursty_rho"], measured["bursty_radius"])
    found.figure("MSE with independent loss", sentence["independent"], measured["independent_mse"])
    found.figure("its ρ", sentence["independent_rho"], measured["independent_radius"])
    found.figure("ratio", sentence["ratio"], measured["bursty_mse"] / measured["independent_mse"])
    found.assert_none()


MARKOV_SECTION = Section("guide/lost-messages.md", "The exact figures")


def test_bursty_loss_mode_coupled_program_example():
    """docs/guide/lost-messages.md "The exact figures": ρ of the Markov map of the mean-loss design, the default design
    and the mode-coupled program's design on the long-burst ring, its ρ(S), and the loss floor it meets.

    Produced by `PYTHONPATH=. python benchmarks/markov_program_example.py`, whose `example` this test calls.
    """
    sentence = find_sentence(
        docs_section(MARKOV_SECTION),
        rf"gives gains with ρ of the Markov map (?P<mean_loss>{FIGURE}) and the default design (?P<default>{FIGURE}),"
        rf" neither mean-square stable; the mode-coupled program \(8 modes\) gives ρ = (?P<radius>{FIGURE}), stable,"
        rf" with ρ\(S\) = (?P<spectral>{FIGURE})\. That is the loss floor itself: .* = (?P<floor>{FIGURE}) a step",
        "the example of the mode-coupled program",
    )
    measured = markov_program_example.example()
    found = Discrepancies("the example of the mode-coupled program")
    found.equal("outcome", "feasible", measured["result"].outcome)
    found.equal("last row", "markov_program", str(measured["result"].history[-1].program))
    found.figure("ρ of the mean-loss design", sentence["mean_loss"], measured["mean_loss_radius"])
    found.figure("ρ of the default design", sentence["default"], measured["default_radius"])
    found.figure("ρ of the design", sentence["radius"], measured["radius"])
    found.figure("its ρ(S)", sentence["spectral"], measured["spectral_radius"])
    found.figure("the loss floor", sentence["floor"], measured["floor"])
    found.assert_none()


BURSTY_MIN_VARIANCE_SECTION = Section("guide/lost-messages.md", "The exact figures")


def test_bursty_min_variance_table():
    """docs/guide/lost-messages.md, min_variance under bursty loss: each noise level's exact bursty MSE of the
    feasible design, before and after the descent, and the information floor; then the same descent from the
    independent-loss design. Produced by `PYTHONPATH=. python benchmarks/bursty_min_variance.py`."""
    section = docs_section(BURSTY_MIN_VARIANCE_SECTION)
    table = table_after(section, "benchmarks/bursty_min_variance.py", "the table of min_variance under bursty loss")
    sentence = find_sentence(
        section,
        rf"lowers the independent-loss MSE from (?P<a>{FIGURE}) to (?P<b>{FIGURE}) and from (?P<c>{FIGURE}) to"
        rf" (?P<d>{FIGURE})",
        "what the descent does from the independent-loss design",
    )
    found = Discrepancies("min_variance under bursty loss")
    for noise, label, (before, after) in zip(
        bursty_min_variance.NOISES, ("0.1·I, 0.1", "0.01·I, 0.1"), (("a", "b"), ("c", "d")), strict=True
    ):
        measured = bursty_min_variance.figures(noise)
        row = table.row({"noise (Σ_w, Σ_v)": label})
        for column, key in (
            ("`feasible`", "feasible"),
            ("before the descent (min-variance SDP)", "before"),
            ("`min_variance` (descended)", "min_variance"),
            ("information floor", "floor"),
        ):
            found.figure(f"{label}: {column}", table.column(row, column), measured[key])
        found.figure(f"{label}: independent loss", sentence[before], measured["independent"])
        found.figure(f"{label}: independent loss, descended", sentence[after], measured["independent_descended"])
    found.assert_none()


# --- 6. the command-line reference -------------------------------------------------------------------------------


def test_cli_reference_has_every_verb():
    """docs/reference/cli.md: its table has one row `| `dse <verb>` | … |` for every verb of the `dse` parser."""
    parser = build_parser()
    verbs = next(action for action in parser._actions if isinstance(action, argparse._SubParsersAction)).choices
    table = table_after("\n".join(page_lines("reference/cli.md")), "# Command line", "the table of verbs")
    listed = [row["verb"].strip("`").removeprefix("dse ") for row in table.rows]
    assert sorted(listed) == sorted(verbs), f"docs/reference/cli.md lists {sorted(listed)}, dse has {sorted(verbs)}"
