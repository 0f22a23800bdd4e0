"""The validation registry and the ``segsim validate`` command line."""

import json
import subprocess
import sys

import pytest

from solver import cli
from solver.validation import Measurement, all_cases, run_case


def test_measurement_pass_fail():
    assert Measurement("x", 1.005, 1.0, 0.01).passed
    assert not Measurement("x", 1.02, 1.0, 0.01).passed
    assert Measurement("x", 1e-13, 0.0, 1e-12, absolute=True).passed
    assert not Measurement("x", float("nan"), 1.0, 0.5).passed


def test_unknown_case_and_parameter():
    with pytest.raises(KeyError, match="unknown validation case"):
        run_case("no-such-case")
    name = next(iter(all_cases()))
    with pytest.raises(KeyError, match="no parameter"):
        run_case(name, not_a_parameter=1)


def test_cli_rejects_unknown_names(capsys):
    assert cli.main(["validate", "no-such-case"]) == 2
    assert "unknown validation case" in capsys.readouterr().err


def test_cli_set_must_name_a_parameter(capsys):
    name = next(iter(all_cases()))
    assert cli.main(["validate", name, "--set", "bogus=1"]) == 2
    assert "bogus" in capsys.readouterr().err


def test_json_line_has_required_fields():
    import numpy as np

    m = Measurement("restitution", np.float64(0.6), 0.6, 0.01, params={"e": 0.6})
    d = json.loads(json.dumps(m.as_json()))
    assert d["passed"] is True and isinstance(d["measured"], float)
    assert set(d) >= {"name", "measured", "expected", "rel_error", "tolerance", "passed",
                      "params"}


def segsim_validate(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "solver.cli", "validate", *args],
                          capture_output=True, text=True, timeout=300)


def json_lines(stdout: str) -> list[dict]:
    lines = stdout.splitlines()
    assert lines, "no output"
    out = [json.loads(line) for line in lines]   # every line is one JSON object
    for d in out:
        assert set(d) >= {"name", "measured", "expected", "tolerance", "rel_error", "passed",
                          "params"}
        assert isinstance(d["passed"], bool)
    return out


# Two quick single-process DEM cases: "incline" passes at its reduced size; "restitution"
# with 4 steps per contact (instead of 50) misses e by up to 34% against a 1% tolerance.
def test_validate_exits_0_when_every_measurement_passes():
    proc = segsim_validate("incline", "--reduced", "--json")
    assert proc.returncode == 0, proc.stderr
    ms = json_lines(proc.stdout)
    assert all(m["passed"] and m["name"] == "incline" for m in ms)


def test_validate_exits_1_when_a_measurement_fails():
    args = ("restitution", "--set", "steps_per_contact=4", "--set", "phases=1")
    proc = segsim_validate(*args, "--json")
    assert proc.returncode == 1, proc.stderr
    ms = json_lines(proc.stdout)
    failed = [m for m in ms if not m["passed"]]
    assert failed and all(m["rel_error"] > m["tolerance"] for m in failed)
    assert all(m["params"]["steps_per_contact"] == 4 for m in failed)
    # the same without --json: a FAIL line per failed measurement, still exit 1
    proc = segsim_validate(*args)
    assert proc.returncode == 1, proc.stderr
    assert sum(line.startswith("FAIL") for line in proc.stdout.splitlines()) == len(failed)


@pytest.mark.parametrize(("args", "message"), [
    (["no-such-case"], "unknown validation case(s) no-such-case; known: "),
    (["incline", "no-such-case"], "unknown validation case(s) no-such-case; known: "),
    (["restitution", "--set", "steps_per_contact"],
     "--set steps_per_contact: expected KEY=VALUE"),
    (["restitution", "--set", "=4"], "--set =4: expected KEY=VALUE"),
    (["restitution", "--set", "bogus=1"],
     "--set bogus: not a parameter of restitution (parameters: restitution: phases, "
     "steps_per_contact)"),
    (["restitution", "--set", "steps_per_contact=fifty"],
     "--set steps_per_contact: must be an integer, like its default 50 in case "
     "'restitution' (got 'fifty')"),
    (["restitution", "--set", "steps_per_contact=2.5"],
     "--set steps_per_contact: must be an integer"),
    (["incline", "--set", "mu=[0.5]"], "--set mu: must be a number"),
    (["restitution", "--set", "steps_per_contact=0"],
     "restitution: --set steps_per_contact=0 rejected: ZeroDivisionError"),
])
def test_validate_usage_errors_exit_2_and_measure_nothing(args, message):
    proc = segsim_validate(*args)
    assert proc.returncode == 2, proc.stderr
    assert f"segsim: {message}" in proc.stderr, proc.stderr
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr


def test_check_parameter_types():
    from solver.validation.registry import check_parameter

    assert check_parameter("c", "n", 3, 5) == 3
    assert check_parameter("c", "x", 3, 0.5) == 3.0 and isinstance(
        check_parameter("c", "x", 3, 0.5), float)
    assert check_parameter("c", "r", [1, 2], (4, 8)) == (1, 2)
    assert check_parameter("c", "t", "k-epsilon", "laminar") == "k-epsilon"
    for value, default in ((True, 5), (2.0, 5), ("3", 0.5), ((1, "a"), (4, 8)), (1, "x")):
        with pytest.raises(ValueError, match="must be"):
            check_parameter("c", "k", value, default)
    with pytest.raises(ValueError, match="must be"):
        run_case("incline", mu="high")
