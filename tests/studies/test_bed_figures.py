"""The bed cases' figure script remakes the docs' figures from the shipped results."""

import json
from pathlib import Path

from solver.studies import bed_figures

DATA = Path(__file__).resolve().parents[2] / "docs" / "data"


def test_the_figures_come_from_the_shipped_results(tmp_path, capsys):
    code = bed_figures.main([str(DATA / "plug_flow.jsonl"),
                             str(DATA / "wave_friction_case.jsonl"),
                             str(DATA / "wave_friction_dispersion_pore.jsonl"),
                             str(DATA / "threshold_case.jsonl"),
                             str(DATA / "threshold_dispersion_pore_2mm.jsonl"),
                             str(DATA / "threshold_dispersion_pore_3mm.jsonl"),
                             str(DATA / "bedload_case.jsonl"),
                             str(DATA / "bedload_dispersion_pore.jsonl"),
                             "--exploratory", str(DATA / "wave_friction.json"),
                             "--unfixed", str(DATA / "steady_levels_3mm.json"),
                             "--out", str(tmp_path)])
    assert code == 0
    assert (tmp_path / "plug_flow.png").stat().st_size > 10_000
    assert (tmp_path / "wave_friction.png").stat().st_size > 10_000
    assert (tmp_path / "threshold.png").stat().st_size > 10_000
    assert (tmp_path / "bedload.png").stat().st_size > 10_000
    printed = json.loads(capsys.readouterr().out)
    # what is drawn is what the case measured
    case = [json.loads(line) for line in (DATA / "wave_friction_case.jsonl").read_text()
            .splitlines() if line]
    ratios = sorted(m["measured"] for m in case
                    if m["params"]["quantity"].startswith("stress_over"))
    assert sorted(r for _, _, r in printed["wave_friction"]["case"]) == ratios
    # and the variant with the turbulence options is drawn beside it, from its own file
    other = [json.loads(line) for line in (DATA / "wave_friction_dispersion_pore.jsonl")
             .read_text().splitlines() if line]
    drawn = printed["wave_friction"]["variants"]["dispersion + pore limit"]
    assert sorted(r for _, n, _, r in drawn if n == 16) == sorted(
        m["measured"] for m in other if m["params"]["quantity"].startswith("stress_over"))
    # the threshold drawn is the one the case measured, from the series it stored
    lines = [(line, "") for line in (DATA / "threshold_case.jsonl").read_text().splitlines()]
    lines += [(line, ", dispersion + pore limit") for d in (2, 3) for line in
              (DATA / f"threshold_dispersion_pore_{d}mm.jsonl").read_text().splitlines()]
    for line, extra in lines:
        m = json.loads(line)
        if m["params"]["quantity"].startswith("threshold_d"):
            size = f"{1e3 * m['params']['diameter_m']:g} mm{extra}"
            assert printed["threshold"][size]["theta_c"] == m["params"]["theta_c"]
            assert printed["threshold"][size]["ratio"] == m["measured"]
    # the bedload points drawn are the levels the case measured, a series per variant of
    # the model (what the grains see of the turbulence)
    for name, extra in (("bedload_case.jsonl", ""),
                        ("bedload_dispersion_pore.jsonl", ", dispersion + pore limit")):
        m = next(m for m in map(json.loads, (DATA / name).read_text().splitlines())
                 if m["params"]["quantity"] == "points_d3mm")
        drawn = printed["bedload"][f"3 mm, n_cross {m['params']['n_cross']}{extra}"]
        assert drawn["theta"] == [v["theta"] for v in m["params"]["levels"]]
        assert drawn["exponent"] == m["params"]["exponent"]


def test_no_known_case_is_an_error(tmp_path):
    empty = tmp_path / "other.jsonl"
    empty.write_text(json.dumps({"name": "womersley", "params": {}}) + "\n")
    assert bed_figures.main([str(empty), "--out", str(tmp_path)]) == 2
