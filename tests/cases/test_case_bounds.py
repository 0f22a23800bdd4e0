"""Physical bounds of the case schema (issue 24): every numeric field is bounded in its
pydantic Field, so the published JSON schema carries the bounds and nothing reaches
``check_case``'s arithmetic unbounded; a case whose estimated step count, memory or output
is beyond reason is refused saying the estimate; and every case the project ships, the
docs show, the tests run or the validation studies build stays valid."""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import pytest

from solver.cases.run import resolve_case_path
from solver.cases.schema import (
    MAX_DEM_STEPS,
    CaseError,
    CaseSpec,
    apply_overrides,
    parse_case,
    read_case_data,
)
from tests.cases.tiny_case import TINY_FLOW, tiny_case

ROOT = Path(__file__).resolve().parents[2]


def _reference() -> dict[str, Any]:
    return read_case_data(resolve_case_path("oscillating_pipe"))


def _module(path: Path):
    """A script that is not a package module (benchmarks/, docs/examples/), imported."""
    spec = importlib.util.spec_from_file_location(path.stem + "_for_bounds", path)
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(path.parent))     # benchmarks import their neighbours
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(path.parent))
    return module


class _Recorded(Exception):
    """Raised by the stand-in for a study's runner once it has the study's first case."""


def _study_case(monkeypatch, name: str) -> dict[str, Any]:
    """The first case the validation study ``name`` would run at its registered defaults
    (``run_case_data``'s ``data``), taken before anything runs."""
    import importlib

    from solver import studies
    from solver.validation.registry import get_case

    studies.load()
    case = get_case(name)
    module = importlib.import_module(case.func.__module__)
    got: list[dict[str, Any]] = []

    def record(data, *args, **kwargs):
        got.append(data)
        raise _Recorded

    monkeypatch.setattr(module, "run_case_data", record)
    with pytest.raises(_Recorded):
        case.func(**case.defaults)
    return got[0]


def _cases() -> list[tuple[str, Any]]:
    """(label, case data or a callable giving it) of every case the project holds."""
    from tests.cases import test_case_run, test_case_schema, test_resume, test_settle

    out: list[tuple[str, Any]] = []
    for f in sorted(resources.files("solver.cases").iterdir(), key=lambda f: f.name):
        if f.name.endswith(".toml"):
            out.append((f"shipped {f.name}", tomllib.loads(f.read_text(encoding="utf-8"))))
    for f in sorted((ROOT / "docs" / "data").glob("*.toml")):
        out.append((f"docs {f.name}", tomllib.loads(f.read_text(encoding="utf-8"))))
    out += [("tests tiny_case", tiny_case()),
            ("tests test_case_schema.BASE", tomllib.loads(test_case_schema.BASE)),
            ("tests test_case_run.TINY", tomllib.loads(test_case_run.TINY.format(
                n_s=24, n_l=12, e=0.5, geometry=test_case_run.COARSE))),
            ("tests test_resume.CASE", tomllib.loads(test_resume.CASE.format(e=0.9))),
            ("tests test_settle.CASE", tomllib.loads(test_settle.CASE.format(max_time=2.0)))]
    for sets in (["contact.k_n=1e10"], ["bed.ke_per_particle=1e-300", "bed.max_time=1000.0"]):
        # test_killed_launcher's stuck settles, as its --set gives them
        overrides = {k: float(v) for k, _, v in (s.partition("=") for s in sets)}
        out.append((f"tests killed launcher {sets}", apply_overrides(tiny_case(), overrides)))
    for script in (ROOT / "benchmarks" / "sweep.py", ROOT / "docs" / "examples" /
                   "run_one_case.py"):
        out.append((f"{script.name} REDUCED",
                    lambda script=script: apply_overrides(_reference(),
                                                          _module(script).REDUCED)))
    return out


@pytest.mark.parametrize(("label", "data"), _cases(), ids=[c[0] for c in _cases()])
def test_every_case_the_project_holds_stays_valid(label, data):
    data = data() if callable(data) else data
    parse_case(data, label)


@pytest.mark.parametrize("name", ["threshold", "wave-friction"])
def test_the_validation_studies_cases_stay_valid(monkeypatch, name):
    """The studies that run whole cases, at their registered defaults: the wave-friction
    one holds its bed with grains 100 times denser than quartz, which the density's bound
    allows."""
    parse_case(_study_case(monkeypatch, name), name)


def test_the_sweeps_in_the_tests_and_docs_stay_valid(tmp_path):
    from service.examples import reference_sweep
    from solver.sweep import load_sweep, parse_sweep
    from tests.sweep import test_spec, test_store, test_sweep_local
    from tests.sweep.conftest import write_sweep

    for i, body in enumerate((test_spec.PRODUCT, test_sweep_local.SWEEP, test_store.POINTS)):
        d = tmp_path / str(i)
        d.mkdir()
        assert load_sweep(write_sweep(d, body)).cases
    assert parse_sweep(reference_sweep(), "service example").cases
    (tmp_path / "base.toml").write_text(TINY_FLOW, encoding="utf-8")
    for axis in ({"field": "mix.large_fraction", "values": [0.4, 0.6]},
                 {"field": "drive.u0", "values": [0.1, 0.3]}):   # the service tests' sweeps
        assert parse_sweep({"sweep": {"name": "s", "base": str(tmp_path / "base.toml")},
                            "axis": [axis]}, "service test").cases


def _numbers(schema: dict[str, Any], defs: dict[str, Any], path: str = "") -> list[tuple]:
    """(dotted path, the number's schema) of every numeric property in a JSON schema."""
    if "$ref" in schema:
        return _numbers(defs[schema["$ref"].rsplit("/", 1)[1]], defs, path)
    out = []
    for key in ("anyOf", "allOf", "oneOf"):
        for sub in schema.get(key, []):
            out += _numbers(sub, defs, path)
    if schema.get("type") in ("number", "integer"):
        out.append((path, schema))
    if schema.get("type") == "array" and "items" in schema:
        out += _numbers(schema["items"], defs, f"{path}[]")
    for name, sub in schema.get("properties", {}).items():
        out += _numbers(sub, defs, f"{path}.{name}" if path else name)
    return out


def test_every_number_in_the_published_schema_has_both_bounds():
    schema = CaseSpec.model_json_schema()
    numbers = _numbers(schema, schema["$defs"])
    assert len(numbers) > 40
    # the ramp's points are checked by its validator, which names the point
    unbounded = [p for p, s in numbers if not p.startswith("drive.mean_gradient_ramp")
                 and not (({"minimum", "exclusiveMinimum"} & set(s))
                          and ({"maximum", "exclusiveMaximum"} & set(s)))]
    assert unbounded == []
    by_path = dict(numbers)
    assert by_path["species[].diameter"]["maximum"] == 1.0
    assert by_path["contact.k_n"]["maximum"] == 1e10
    assert by_path["geometry.pipe_length"]["maximum"] == 100.0


def _problems(overrides: dict[str, Any], base: dict[str, Any] | None = None
              ) -> list[tuple[str, str]]:
    data = apply_overrides(base if base is not None else _reference(), overrides)
    with pytest.raises(CaseError) as info:
        parse_case(data, "case")
    return info.value.problems


@pytest.mark.parametrize(("overrides", "field", "words"), [
    # the values: the 500 (an OverflowError in check_case), the traceback, the
    # grain wider than the pipe, the run that failed in mpiexec, the settle without end
    ({"species[0].diameter": 7.75e185}, "species[0].diameter", "must be <= 1 (got 7.75e+185)"),
    ({"geometry.pipe_diameter": 1e300}, "geometry.pipe_diameter", "must be <= 10"),
    ({"geometry.pipe_length": 1e300}, "geometry.pipe_length", "must be <= 100"),
    ({"contact.k_n": 1e30}, "contact.k_n", "must be <= 1e+10"),
    ({"liquid.density": 1e300}, "liquid.density", "must be <="),
    ({"drive.u0": 1e300}, "drive.u0", "must be <= 10"),
    ({"run.periods": 1e300}, "run.periods", "must be <="),
    ({"run.seed": 2**64}, "run.seed", "must be <="),
    # within every field's bounds, but beyond reason together
    ({"run.dt": 1e-12}, "run.dt", "about 2.01e+12 DEM steps, a step of 1e-12 s (run.dt)"),
    ({"run.periods": 1e5}, "run.periods", "about 3.87e+09 DEM steps, a step of 4.65e-06 s"),
    ({"bed.max_time": 1e4}, "bed.max_time", "DEM steps"),
    ({"species[0].density": 1e-300}, "species[0].density", "DEM steps"),
    ({"species[0].diameter": 1e-200}, "species[0].diameter", "about inf DEM steps"),
    # every diameter's cube underflows: a memory estimate, not a ZeroDivisionError (the
    # service's fuzz found it)
    ({"species[0].diameter": 5e-324, "species[1].diameter": 5e-324}, "species[0].diameter",
     "inf GB of memory"),
    ({"geometry.pipe_diameter": 10.0, "geometry.pipe_length": 100.0},
     "geometry.pipe_diameter", "GB of memory"),
    ({"geometry.n_cross": 256, "geometry.n_axial": 4096}, "geometry.n_axial", "GB of memory"),
    ({"run.snapshots_per_period": 1e5, "geometry.n_cross": 48}, "run.snapshots_per_period",
     "snapshots of 1600 grains and 36864 cells"),
])
def test_out_of_bounds_and_beyond_reason_name_the_field(overrides, field, words):
    problems = _problems(overrides)
    assert any(f == field and words in m for f, m in problems), problems


def test_a_grain_wider_than_the_pipe_is_told_so_alone():
    assert _problems({"species[1].diameter": 0.06}) == [
        ("species[1].diameter", "0.06 m is not smaller than the pipe diameter 0.05 m")]


def test_the_step_estimate_is_the_solvers_default_step():
    """check_bounds's DEM step (said in its message) is the contact law's, t_c/20 of the
    stiffest pair (schema.contact_steps: the step before an oscillating-flow case fits it
    to its output times, which shortens it by less than half), for a mix whose lightest
    grain is not the first species and a wall restitution of its own."""
    from solver.cases.schema import contact_steps

    base = apply_overrides(_reference(), {"species[0].density": 3000.0,
                                          "species[1].diameter": 0.0015,
                                          "contact.restitution_wall": 0.2})
    dt, _ = contact_steps(parse_case(base))
    problems = _problems({"run.periods": 1e5}, base)
    step = float(re.search(r"a step of (\S+) s", problems[0][1]).group(1))
    assert step == pytest.approx(dt, rel=2e-3)
    assert problems[0][1].startswith(f"about {(1e5 * 0.18 + 1.0) / dt:.3g} DEM steps")
    assert MAX_DEM_STEPS < (1e5 * 0.18 + 1.0) / dt


@pytest.mark.parametrize(("value", "field"), [
    ("species[0].diameter=7.75e185", "species[0].diameter"),
    ("species[1].diameter=0.06", "species[1].diameter"),
    ("geometry.pipe_length=1e300", "geometry.pipe_length"),
    ("contact.k_n=1e30", "contact.k_n"),
    ("run.dt=1e-12", "run.dt"),
])
def test_segsim_run_refuses_them_in_one_line_and_writes_nothing(tmp_path, value, field):
    proc = subprocess.run([sys.executable, "-m", "solver.cli", "run", "oscillating_pipe",
                           "--set", value], capture_output=True, text=True, cwd=tmp_path,
                          timeout=120, env={**os.environ,
                                            "SEGSIM_CACHE": str(tmp_path / "cache")})
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and f": {field}: " in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_blocks_thinner_than_the_liquids_halo_are_refused_before_the_bed_settles():
    """A pipe cut into axial blocks thinner than the liquid's halo is refused by the case
    check, naming the ranks (it used to fail only when the liquid's exchanger was built,
    after the bed's settle), with the halo the solver uses."""
    import inspect

    from solver.cases.schema import LIQUID_HALO
    from solver.model import Model

    assert inspect.signature(Model.coupled).parameters["halo"].default == LIQUID_HALO
    # co-located, every rank holds a liquid block (the shipped case's "auto" layout puts
    # 2 ranks' liquid on one of them)
    data = apply_overrides(_reference(), {"geometry.n_axial": 4,
                                          "coupling.layout": "colocated"})
    assert parse_case(data, "case", ranks=1).geometry.n_axial == 4       # one rank: fine
    with pytest.raises(CaseError) as info:
        parse_case(data, "case", ranks=2)
    assert info.value.problems == [("--ranks", "2 rank(s) cut the liquid's 4 axial cells "
                                    "into blocks of 2, fewer than its halo of 3 layers: use "
                                    "at most 1 rank(s), or more geometry.n_axial")]
