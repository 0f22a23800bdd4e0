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
    assert after.replace(table, rd.page_table(before)) == before


def test_a_page_without_the_markers_is_named(short_run, tmp_path, capsys):
    (tmp_path / rd.PAGE).write_text("# no table\n", encoding="utf-8")
    assert rd.main([str(short_run), "--docs", str(tmp_path), "--check"]) == 2
    assert f"{tmp_path / rd.PAGE}: no {rd.BEGIN}" in capsys.readouterr().err
