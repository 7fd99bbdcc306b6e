"""The docs tell the current story, and what they quote is what the committed records give.

* Every table that ``docs/*.md`` quote under a line ``shiftrl report docs/runs/<sweep>`` is regenerated from that
  sweep's records: the sweep's experiment report (:func:`shiftrl.experiments.sweeps.rebuild_report`, the function
  behind ``shiftrl report``) runs on a temporary copy of the directory, so no committed file is rewritten. The
  quoted table must be one of the regenerated ``table.md``'s tables, line for line, and the committed ``table.md``
  (and the CSVs beside its figures) must be what the report writes today. ``docs/results.md`` holds no other
  tables: its numbers are the report's, not retyped.
* ``docs/runs/`` holds exactly what README.md and ``docs/*.md`` cite, and every cited path exists.
* No lab-notebook wording: measurements are named by date and commit (CHANGELOG.md keeps the history).

Report generation only, no runs: a few seconds per sweep at most.
"""

from __future__ import annotations

import functools
import math
import re
import shutil
from pathlib import Path
from unittest import mock

import matplotlib
import pytest
from matplotlib.figure import Figure

matplotlib.use("Agg")  # the reports draw figures; no display here

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
RUNS = DOCS / "runs"
RESULTS = DOCS / "results.md"

CITING = (ROOT / "README.md", *sorted(DOCS.glob("*.md")))
"""The files whose citations keep a directory of docs/runs/ (and whose citations must resolve)."""

_MARKER = re.compile(r"^`shiftrl report docs/runs/([^`/\s]+)`")
"""The line above a quoted table that names the sweep it comes from."""

_CITATION = re.compile(r"docs/runs/([A-Za-z0-9_+-]+(?:\.[A-Za-z0-9_+-]+)*)")
"""``docs/runs/<name>`` in running text; a placeholder such as ``docs/runs/<name>`` does not match."""

_DOC_PATH = re.compile(r"docs/[A-Za-z0-9_-]+\.md")
_LINK = re.compile(r"\]\(([^)\s]+)\)")

# Spelt in two parts so that this file passes its own check.
_NOTEBOOK_WORD = re.compile("sess" + "ion", re.IGNORECASE)
_TEXT_SUFFIXES = {".md", ".py", ".txt", ".json", ".csv", ".toml", ".cfg", ".ini", ".yaml", ".yml"}


def _tables(lines: list[str]) -> list[tuple[int, list[str]]]:
    """Markdown tables: ``(index of the first row, rows)`` for each maximal run of lines starting with ``|``."""
    out: list[tuple[int, list[str]]] = []
    i = 0
    while i < len(lines):
        if lines[i].startswith("|"):
            j = i
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            out.append((i, lines[i:j]))
            i = j
        else:
            i += 1
    return out


def _label(lines: list[str], first_row: int) -> str | None:
    """The sweep named by the ``shiftrl report docs/runs/<sweep>`` line just above a table (blank lines between)."""
    k = first_row - 1
    while k >= 0 and not lines[k].strip():
        k -= 1
    match = _MARKER.match(lines[k]) if k >= 0 else None
    return match.group(1) if match else None


def _quoted() -> list[tuple[str, str, int, list[str]]]:
    """``(doc, sweep, line number, rows)`` of every table that docs/*.md quote from a sweep's report."""
    out = []
    for doc in sorted(DOCS.glob("*.md")):
        lines = doc.read_text(encoding="utf-8").splitlines()
        for first, rows in _tables(lines):
            sweep = _label(lines, first)
            if sweep is not None:
                out.append((doc.name, sweep, first + 1, rows))
    return out


QUOTED = _quoted()
QUOTED_SWEEPS = sorted({sweep for _, sweep, _, _ in QUOTED})


@functools.cache
def _regenerated(sweep: str, tmp_root: Path) -> Path:
    """The sweep's directory copied under ``tmp_root`` with its report rebuilt there (once per sweep)."""
    from shiftrl.experiments.sweeps import rebuild_report

    source = RUNS / sweep
    assert (source / "config.json").is_file(), f"docs quote docs/runs/{sweep}, which is no sweep directory"
    copy = tmp_root / sweep
    shutil.copytree(source, copy)
    # The figures are drawn but not rendered: this test compares tables and CSVs, never PNG bytes, and rendering
    # was half its time (cProfile, 2026-12-22: savefig 25 of 54 s). tests/test_report.py renders them.
    with mock.patch.object(Figure, "savefig", _no_render):
        rebuild_report(copy, runs_root=RUNS)  # a rule's directory reads the other sweeps where they are
    return copy


def _no_render(self: Figure, fname: object, *args: object, **kwargs: object) -> None:
    if isinstance(fname, (str, Path)):
        Path(fname).write_bytes(b"")


@pytest.fixture(scope="module")
def report_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("reports")


def test_the_docs_quote_report_tables() -> None:
    # Guards the parametrisation below: a marker that stops matching must not silently leave nothing to check.
    assert QUOTED, "no table of docs/*.md is quoted under a `shiftrl report docs/runs/<sweep>` line"


def test_every_table_of_results_md_is_a_report_table() -> None:
    lines = RESULTS.read_text(encoding="utf-8").splitlines()
    unlabelled = [first + 1 for first, _ in _tables(lines) if _label(lines, first) is None]
    assert not unlabelled, (
        f"docs/results.md: the tables at lines {unlabelled} name no sweep; every table there is quoted from "
        "`shiftrl report docs/runs/<sweep>` (write that line above it)"
    )


@pytest.mark.parametrize("sweep", QUOTED_SWEEPS)
def test_quoted_tables_are_what_shiftrl_report_writes(sweep: str, report_root: Path) -> None:
    copy = _regenerated(sweep, report_root)
    fresh = (copy / "table.md").read_text(encoding="utf-8")
    fresh_tables = [rows for _, rows in _tables(fresh.splitlines())]
    for doc, name, line, rows in QUOTED:
        if name != sweep:
            continue
        assert rows in fresh_tables, (
            f"docs/{doc}:{line}: the table quoted from docs/runs/{sweep} is not what `shiftrl report` writes "
            f"today:\n{fresh}"
        )
    committed = (RUNS / sweep / "table.md").read_text(encoding="utf-8")
    assert committed == fresh, f"docs/runs/{sweep}/table.md differs from what `shiftrl report` writes today"
    for csv in sorted(copy.glob("*.csv")):
        kept = RUNS / sweep / csv.name
        assert kept.is_file() and _same_csv(kept.read_text(encoding="utf-8"), csv.read_text(encoding="utf-8")), (
            f"docs/runs/{sweep}/{csv.name} differs from what `shiftrl report` writes today"
        )


def _same_csv(kept: str, fresh: str) -> bool:
    """Equal cell by cell, numbers to 10 significant digits: scipy's bootstrap sums its resamples with the CPU's
    vector instructions, and on another CPU a CI bound can differ in its last bit (2026-12-23: −97.032317448
    against −97.03231744799999 on an AMD EPYC with AVX-512)."""
    a, b = kept.splitlines(), fresh.splitlines()
    if len(a) != len(b):
        return False
    for row_a, row_b in zip(a, b, strict=True):
        cells_a, cells_b = row_a.split(","), row_b.split(",")
        if len(cells_a) != len(cells_b):
            return False
        for x, y in zip(cells_a, cells_b, strict=True):
            if x == y:
                continue
            try:
                if not math.isclose(float(x), float(y), rel_tol=1e-10, abs_tol=1e-12):
                    return False
            except ValueError:
                return False
    return True


def _citations() -> dict[str, list[str]]:
    cited: dict[str, list[str]] = {}
    for doc in CITING:
        for name in _CITATION.findall(doc.read_text(encoding="utf-8")):
            cited.setdefault(name, []).append(doc.relative_to(ROOT).as_posix())
    return cited


def test_every_cited_run_directory_exists() -> None:
    missing = {name: docs for name, docs in _citations().items() if not (RUNS / name).exists()}
    assert not missing, f"cited but not in docs/runs/: {missing}"


def test_every_run_directory_is_cited() -> None:
    cited = set(_citations())
    uncited = sorted(p.name for p in RUNS.iterdir() if p.name not in cited)
    assert not uncited, (
        f"docs/runs/ entries that README.md and docs/*.md do not cite: {uncited} (cite them, or `git rm -r` them; "
        "git history keeps them)"
    )


def test_doc_paths_and_relative_links_resolve() -> None:
    # CHANGELOG.md is left out on purpose: history names files that no longer exist.
    sources = [*CITING, *sorted((ROOT / "src").rglob("*.py"))]
    broken = []
    for path in sources:
        text = path.read_text(encoding="utf-8")
        broken += [f"{path.relative_to(ROOT)}: {ref}" for ref in _DOC_PATH.findall(text) if not (ROOT / ref).is_file()]
        if path.suffix == ".md":
            for target in _LINK.findall(text):
                if "://" in target or target.startswith(("#", "mailto:")):
                    continue
                if not (path.parent / target.split("#", 1)[0]).exists():
                    broken.append(f"{path.relative_to(ROOT)}: ]({target})")
    assert not broken, f"references to files that do not exist: {broken}"


def _project_text_files() -> list[Path]:
    files = [ROOT / name for name in ("README.md", "CHANGELOG.md", "Makefile", "pyproject.toml")]
    for top in ("docs", "src", "tests", "bench"):
        files += [
            p
            for p in (ROOT / top).rglob("*")
            if p.is_file() and p.suffix in _TEXT_SUFFIXES and "__pycache__" not in p.parts
        ]
    return [p for p in files if p.is_file()]


def test_no_lab_notebook_wording() -> None:
    assert (ROOT / "CHANGELOG.md").is_file(), "CHANGELOG.md holds the history of the results"
    hits = []
    for path in _project_text_files():
        for number, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            if _NOTEBOOK_WORD.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()[:100]}")
    assert not hits, "name the measurement's date and commit instead:\n" + "\n".join(hits)


def test_same_csv_allows_the_last_bits_only() -> None:
    kept = "method,mean,ci_low\nh2o,-88.1524304,-97.032317448\n"
    assert _same_csv(kept, "method,mean,ci_low\nh2o,-88.1524304,-97.03231744799999\n")
    assert not _same_csv(kept, "method,mean,ci_low\nh2o,-88.1524304,-97.0323175\n")
    assert not _same_csv(kept, "method,mean,ci_low\nh2o,-88.1524304,-97.032317448,1\n")
    assert not _same_csv(kept, "method,mean,ci_low\ndarc,-88.1524304,-97.032317448\n")
    assert not _same_csv(kept, kept + "bc,1,2\n")
