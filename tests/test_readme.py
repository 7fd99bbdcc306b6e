"""README.md's examples run, and its result tables are the committed records'.

* Every ```bash and ```python block of README.md runs, in the order written, in one temporary directory (a later
  block uses what an earlier one wrote, as a reader's shell would), as a subprocess with this checkout's ``src``
  first on the path; an example that exits non-zero fails the test. ``make demo`` and ``make test`` are left out
  (they install a venv and run for minutes), and so are ```text blocks, which show syntax or output. Budgets are
  cut here, never in the README: every ``--preset`` becomes ``smoke``, ``PRESETS["..."]`` becomes
  ``PRESETS["smoke"]``, and the budgets stated outside a preset shrink (:data:`SHRINK`).
* Every results table of README.md (a header starting ``| method |``) names the sweeps it quotes in the line above
  it (``docs/runs/<sweep>``), and each of its cells is the cell of the same row and column of one of those sweeps'
  committed ``table.md`` (tests/test_docs.py checks that those are what ``shiftrl report`` writes today).
* README.md names today's :data:`shiftrl.transfer.RECOMMENDED`, which its examples run.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

_FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)
_MAKE = re.compile(r"^\s*make (demo|test)\b.*$", re.M)
_PRESET_FLAG = re.compile(r"--preset[ =](?!smoke\b)[\w-]+")
_PRESET_KEY = re.compile(r"""PRESETS\[(["'])(?!smoke\1)[\w-]+\1\]""")
_RUN_VERB = re.compile(r"\bshiftrl (gridworld|highway|mujoco|transfer)\b")
_SWEEP = re.compile(r"docs/runs/([A-Za-z0-9_+.-]+)")

SHRINK = {"20_000": "2_000"}
"""Budgets the README states outside a preset, and what they become here: the data collection's steps (a tenth,
the smoke presets' scale). Each must occur in some block, so that a README edit cannot silently put full budgets
into the test."""


def _blocks() -> list[tuple[int, str, str]]:
    """``(line number, language, body)`` of every fenced block of README.md."""
    text = README.read_text(encoding="utf-8")
    return [(text[: m.start()].count("\n") + 1, m.group(1), m.group(2)) for m in _FENCE.finditer(text)]


def _runnable() -> list[tuple[int, str, str]]:
    """The blocks the test runs, with the test's cuts applied: ``(line number, language, script)``."""
    out = []
    for line, language, body in _blocks():
        for old, new in SHRINK.items():
            body = body.replace(old, new)
        if language == "bash":
            body = _PRESET_FLAG.sub("--preset smoke", _MAKE.sub("", body))
            # A run verb without --preset would run at its default preset (the gridworld's is the paper's: minutes).
            for command in body.replace("\\\n", " ").splitlines():
                if _RUN_VERB.search(command) and not command.lstrip().startswith("#"):
                    assert "--preset smoke" in command, f"README.md:{line}: name a --preset in {command.strip()!r}"
        elif language == "python":
            body = _PRESET_KEY.sub('PRESETS["smoke"]', body)
        else:
            continue
        if body.strip() and not all(s.lstrip().startswith("#") for s in body.split("\n") if s.strip()):
            out.append((line, language, body))
    return out


def test_the_readme_has_examples_and_the_cuts_apply() -> None:
    blocks = _runnable()
    assert {language for _, language, _ in blocks} == {"bash", "python"}
    examples = "".join(body for _, language, body in _blocks() if language in ("bash", "python"))
    missing = [old for old in SHRINK if old not in examples]
    assert not missing, f"SHRINK names budgets that no ```bash or ```python block of README.md has: {missing}"


# Timeout: the examples take about a minute of CPU, but on a 2-core machine shared with experiments a subprocess
# can wait long for the CPU; pyproject's 300 s default would fail a correct README.
@pytest.mark.timeout(1800)
def test_every_readme_example_runs(tmp_path: Path) -> None:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "src"), env.get("PYTHONPATH")]))
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])  # this venv's shiftrl
    env["MPLBACKEND"] = "Agg"  # reports draw figures; no display here
    # One torch thread, as conftest gives the tests: the README's Python blocks run at torch's default (the cores),
    # and beside another xdist worker two threads contend for one core (the quick start's block: 43 s, not 3 s).
    env["OMP_NUM_THREADS"] = "1"
    for line, language, script in _runnable():
        command = (
            ["bash", "-e", "-o", "pipefail", "-c", script] if language == "bash" else [sys.executable, "-c", script]
        )
        res = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True)
        assert res.returncode == 0, (
            f"README.md:{line}: the ```{language} block exited with {res.returncode}\n{script}\n"
            f"--- stdout\n{res.stdout[-3000:]}\n--- stderr\n{res.stderr[-3000:]}"
        )


def _rows(lines: list[str]) -> list[list[str]]:
    return [[cell.strip() for cell in row.strip().strip("|").split("|")] for row in lines]


def _tables(text: str) -> list[tuple[int, str, list[str]]]:
    """``(line number, the non-blank line above, rows)`` of every maximal run of lines starting with ``|``."""
    lines, out, i = text.splitlines(), [], 0
    while i < len(lines):
        j = i
        while j < len(lines) and lines[j].startswith("|"):
            j += 1
        if j > i:
            above = next((lines[k] for k in range(i - 1, -1, -1) if lines[k].strip()), "")
            out.append((i + 1, above, lines[i:j]))
        i = max(j, i + 1)
    return out


def test_readme_tables_quote_the_committed_records() -> None:
    tables = [t for t in _tables(README.read_text(encoding="utf-8")) if t[2][0].startswith("| method |")]
    assert tables, "README.md shows no results table (a header starting `| method |`)"
    for line, above, rows in tables:
        sweeps = _SWEEP.findall(above)
        assert sweeps, f"README.md:{line}: name the sweep(s) of this table (`docs/runs/<sweep>`) in the line above it"
        header, *body = _rows(rows)
        body = body[1:]  # the |---| alignment row
        quoted: list[dict[str, dict[str, str]]] = []
        for sweep in sweeps:
            first = _tables((ROOT / "docs" / "runs" / sweep / "table.md").read_text(encoding="utf-8"))[0][2]
            their_header, _, *their_rows = _rows(first)
            missing = [h for h in header if h not in their_header]
            assert not missing, f"README.md:{line}: docs/runs/{sweep}/table.md has no column {missing}"
            quoted.append({row[0]: dict(zip(their_header, row, strict=True)) for row in their_rows})
        for row in body:
            mine = dict(zip(header, row, strict=True))
            assert any(row[0] in q and all(q[row[0]][h] == v for h, v in mine.items()) for q in quoted), (
                f"README.md:{line}: the row {row[0]!r} is not the row of that name in {', '.join(sweeps)}'s table.md"
            )


def test_readme_names_the_recommended_method() -> None:
    # The quick start and the examples run the recommended method by name; when RECOMMENDED changes, this points
    # at the README that still shows the old one.
    from shiftrl._methods import RECOMMENDED

    text = README.read_text(encoding="utf-8")
    assert f"`shiftrl.transfer.RECOMMENDED`, today **`{RECOMMENDED}`**" in text, (
        f"README.md, 'Which method': the recommended method is now {RECOMMENDED!r}; update the README's examples too"
    )
