"""docs/reference-case.md's result table comes from a run (solver/studies/reference_docs.py):
its t = 0 column is what the shipped case gives from a bed settled afresh, exactly at the
page's rounding; and the command that writes the page writes what it checks."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from solver.io.metrics import read_metrics
from solver.studies import reference_docs as rd

DOCS = Path(__file__).resolve().parents[2] / "docs"

pytestmark = pytest.mark.mpi


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """The shipped reference case on its default ranks to t/T = 0.05, its bed settled in
    an empty cache (a new user's first run): its t = 0 metrics are the full run's."""
    d = tmp_path_factory.mktemp("reference-t0")
    done = subprocess.run([sys.executable, "-m", "solver.cli", "run", "oscillating_pipe",
                           "--out", str(d / "out"), "--set", "run.periods=0.05",
                           "--set", "output.figures=false"],
                          env={**os.environ, "SEGSIM_CACHE": str(d / "cache")},
                          capture_output=True, text=True,
                          timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    return d / "out"


def test_the_pages_t0_column_is_a_fresh_beds(short_run, capsys):
    code = rd.main([str(short_run), "--docs", str(DOCS), "--check", "--columns", "t0"])
    assert code == 0, capsys.readouterr().err


def test_the_command_writes_the_table_it_checks(short_run, tmp_path):
    docs = tmp_path / "docs"
    (docs / "figures").mkdir(parents=True)
    shutil.copy(DOCS / rd.PAGE, docs / rd.PAGE)
    assert rd.main([str(short_run), "--docs", str(docs)]) == 0
    table = rd.page_table((docs / rd.PAGE).read_text(encoding="utf-8"))
    data = read_metrics(short_run / "metrics.zarr")
    assert table == rd.result_table(data)
    assert table.splitlines()[0] == "| metric | t = 0 | t/T = 0.05 |"
    assert rd.main([str(short_run), "--docs", str(docs), "--check"]) == 0
    for name in rd.FIGURES:
        assert (docs / "figures" / f"reference_{name}.png").stat().st_size > 10_000
    # the rest of the page is left as it was
    before = (DOCS / rd.PAGE).read_text(encoding="utf-8")
    after = (docs / rd.PAGE).read_text(encoding="utf-8")
    assert after.replace(rd.page_block(after), rd.page_block(before)) == before
    # and it names the instruction set the run was made with
    assert rd.page_instruction_set(after) == rd.run_instruction_set(data) is not None


PAGE = """text
<!-- reference-result -->
| metric | t = 0 | t/T = 5.6 |
|---|---|---|
| mean height of S above the pipe bottom | 5.11 mm | 4.59 mm |
| mean height of L | 5.57 mm | 6.14 mm |
| segregation index (h̄_L − h̄_S)/d̄ | 0.182 | 0.620 |
| L share of the grains seen from above | 39.3% | 51.8% |
| bed-surface height, standard deviation along the axis | 0.22 mm | 0.23 mm |

Made on the instruction set `znver3/0123abcd` (numba's target: LLVM CPU/feature digest).
<!-- /reference-result -->
more text
"""


def test_the_check_is_exact_on_the_page_s_instruction_set_and_within_round_off_elsewhere():
    assert rd.page_instruction_set(PAGE) == "znver3/0123abcd"
    theirs = rd.columns(rd.page_table(PAGE), "t0")
    # what this machine's fresh bed gave against a page made on another CPU
    ours = [r[:] for r in theirs]
    ours[0][1], ours[2][1], ours[3][1] = "5.12 mm", "0.183", "39.8%"
    assert rd.within_round_off(ours, theirs)
    ours[3][1] = "40.4%"        # 1.1 points: more than round-off moves the share
    assert not rd.within_round_off(ours, theirs)
    ours[3][1], ours[2][1] = "39.3%", "0.203"
    assert not rd.within_round_off(ours, theirs)
    assert not rd.within_round_off(ours[:4], theirs)


def test_check_exit_codes_follow_the_instruction_set(tmp_path, monkeypatch):
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / rd.PAGE).write_text(PAGE, encoding="utf-8")
    table = rd.page_table(PAGE).replace("| 5.11 mm |", "| 5.12 mm |")
    data = {"attrs": {"provenance": {"instruction_set": "znver3/0123abcd"}}}
    monkeypatch.setattr(rd, "result_table", lambda _: table)
    monkeypatch.setattr("solver.io.metrics.read_metrics", lambda _: data)
    (tmp_path / "out" / "metrics.zarr").mkdir(parents=True)
    args = [str(tmp_path / "out"), "--docs", str(docs), "--check", "--columns", "t0"]
    assert rd.main(args) == 1           # the page's own instruction set: exact
    data["attrs"]["provenance"]["instruction_set"] = "skylake-avx512/89abcdef"
    assert rd.main(args) == 0           # another: 0.01 mm is within round-off


def test_a_page_without_the_markers_is_named(short_run, tmp_path, capsys):
    (tmp_path / rd.PAGE).write_text("# no table\n", encoding="utf-8")
    assert rd.main([str(short_run), "--docs", str(tmp_path), "--check"]) == 2
    assert f"{tmp_path / rd.PAGE}: no {rd.BEGIN}" in capsys.readouterr().err
