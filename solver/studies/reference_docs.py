"""docs/reference-case.md's result table and figures, made from a run of the reference case.

One command remakes them from the shipped code::

    segsim run oscillating_pipe --out OUT           # the shipped case: seed 1, 2 ranks
    python -m solver.studies.reference_docs OUT --docs docs

It writes the table between the markers ``<!-- reference-result -->`` and
``<!-- /reference-result -->`` of ``docs/reference-case.md`` and the figures the page shows
(``segsim plot``'s, as ``docs/figures/reference_<name>.png``). With ``--check`` it writes
nothing and exits 1 if the page's table is not the run's (``--columns t0``: the t = 0
column only, which a run of any length shares with the full one); the test suite checks the
t = 0 column against a bed settled afresh (tests/studies/test_reference_docs.py). The page
names the instruction set its run was made with (the DEM's fastmath code rounds by it):
on that instruction set the check is exact, on another within the round-off the page
states (:data:`ROUND_OFF`).
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np

BEGIN, END = "<!-- reference-result -->", "<!-- /reference-result -->"
PAGE = "reference-case.md"
#: segsim plot's figures that the page shows, as docs/figures/reference_<name>.png
FIGURES = ("top_view", "distribution_change", "segregation", "surface_profile")


def result_rows(data: dict[str, Any], at: int) -> list[str]:
    """The table's cells for metrics index ``at`` of ``data`` (:func:`read_metrics`), in
    the page's units and rounding: S's and L's mean heights (mm), the segregation index,
    L's share of the grains seen from above, the surface height's standard deviation
    along the axis (mm). The large species is the last (the reference case's L)."""
    h = 1e3 * data["mean_height"][at]
    top = 100.0 * data["visible_fraction"][at]
    surface = 1e3 * np.nanstd(data["surface_height"][at])
    return [f"{h[0]:.2f} mm", f"{h[-1]:.2f} mm", f"{data['segregation_index'][at]:.3f}",
            f"{top[-1]:.1f}%", f"{surface:.2f} mm"]


METRICS = ("mean height of S above the pipe bottom", "mean height of L",
           "segregation index (h̄_L − h̄_S)/d̄", "L share of the grains seen from above",
           "bed-surface height, standard deviation along the axis")


#: How far round-off moves each row of the table (the page's "What round-off moves":
#: another rank count, CPU or build moves the index by about 0.02, heights by up to
#: 0.1 mm, the top-view share by about a point); the surface's spread is a height too.
ROUND_OFF = (0.1, 0.1, 0.02, 1.0, 0.1)
#: the line after the table that names the instruction set the run was made with
MADE_ON = "Made on the instruction set `{}` (numba's target: LLVM CPU/feature digest)."


def result_table(data: dict[str, Any]) -> str:
    """The Markdown table of the run's metrics at t = 0 and at its end."""
    period = data["attrs"].get("period")
    t_end = float(data["time"][-1])
    end = f"t/T = {t_end / period:.3g}" if period else f"t = {t_end:.3g} s"
    lines = [f"| metric | t = 0 | {end} |", "|---|---|---|"]
    for name, first, last in zip(METRICS, result_rows(data, 0), result_rows(data, -1),
                                 strict=True):
        lines.append(f"| {name} | {first} | {last} |")
    return "\n".join(lines)


def page_block(text: str, where: str = PAGE) -> str:
    """What lies between the page's markers (raises ValueError naming ``where``)."""
    m = re.search(re.escape(BEGIN) + r"\n(.*?)\n" + re.escape(END), text, re.S)
    if m is None:
        raise ValueError(f"{where}: no {BEGIN} ... {END} block")
    return m.group(1)


def page_table(text: str, where: str = PAGE) -> str:
    """The table between the page's markers (raises ValueError naming ``where``)."""
    return "\n".join(line for line in page_block(text, where).splitlines()
                     if line.startswith("|"))


def page_instruction_set(text: str) -> str | None:
    """The instruction set the page's table was made with, if it says."""
    m = re.search(re.escape(MADE_ON).replace(r"\{\}", "(.*?)"), page_block(text))
    return m.group(1) if m else None


def run_instruction_set(data: dict[str, Any]) -> str | None:
    """The instruction set a run was made with, from its metrics' provenance."""
    prov = data["attrs"].get("provenance") or {}
    return prov.get("instruction_set") if isinstance(prov, dict) else None


def _number(cell: str) -> float:
    """The number of a table cell ("5.11 mm", "39.3%", "0.182")."""
    return float(cell.split()[0].removesuffix("%"))


def within_round_off(ours: list[list[str]], theirs: list[list[str]]) -> bool:
    """Whether two tables' body cells (:func:`columns`) name the same metrics and their
    numbers agree within :data:`ROUND_OFF`, row by row."""
    if len(ours) != len(theirs):
        return False
    for a, b, tol in zip(ours, theirs, ROUND_OFF, strict=False):
        if a[0] != b[0]:
            return False
        for x, y in zip(a[1:], b[1:], strict=True):
            if abs(_number(x) - _number(y)) > tol + 1e-9:
                return False
    return True


def columns(table: str, which: str) -> list[list[str]]:
    """The table's body cells: every column (``which`` 'all') or the metric and t = 0
    (``'t0'``)."""
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in table.splitlines()[2:]]
    return [r[:2] for r in rows] if which == "t0" else rows


def main(argv: list[str] | None = None) -> int:
    from solver.io.metrics import read_metrics
    from solver.io.rundir import RunDirectory
    from solver.plot import plot_run

    ap = argparse.ArgumentParser(prog="python -m solver.studies.reference_docs",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="the reference run's output directory (metrics.zarr)")
    ap.add_argument("--docs", default="docs", help="the docs directory (default: docs)")
    ap.add_argument("--check", action="store_true",
                    help="write nothing; exit 1 if the page's table is not the run's")
    ap.add_argument("--columns", choices=("all", "t0"), default="all",
                    help="with --check: compare every column, or the t = 0 one only")
    args = ap.parse_args(argv)
    run_dir = RunDirectory(Path(args.out))
    if not run_dir.metrics.is_dir():
        print(f"{run_dir.metrics}: no metrics store", file=sys.stderr)
        return 2
    data = read_metrics(run_dir.metrics)
    table = result_table(data)
    page = Path(args.docs) / PAGE
    text = page.read_text(encoding="utf-8")
    try:
        old = page_table(text, str(page))
    except ValueError as exc:
        print(exc, file=sys.stderr)
        return 2
    if args.check:
        ours, theirs = columns(table, args.columns), columns(old, args.columns)
        made_on, run_on = page_instruction_set(text), run_instruction_set(data)
        # fastmath code rounds by the instruction set: exact only on the page's own
        same = made_on is not None and made_on == run_on
        if ours == theirs or (not same and within_round_off(ours, theirs)):
            how = "exactly" if ours == theirs else (
                f"within round-off: made on {made_on}, this run on {run_on}")
            print(f"{page}: the table is this run's ({args.columns}, {how})")
            return 0
        print(f"{page}: the table is not this run's (page made on {made_on}, this run on "
              f"{run_on})\n--- the page\n{old}\n--- the run\n{table}", file=sys.stderr)
        return 1
    block = f"{table}\n\n{MADE_ON.format(run_instruction_set(data))}"
    page.write_text(text.replace(page_block(text), block), encoding="utf-8")
    figures = {p.stem: p for p in plot_run(run_dir.path)}
    for name in FIGURES:
        shutil.copyfile(figures[name], Path(args.docs) / "figures" / f"reference_{name}.png")
    print(f"{page}: the table written; docs/figures/reference_*.png: {', '.join(FIGURES)}")
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
