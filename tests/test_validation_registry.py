"""The validation registry and the ``segsim validate`` command line."""

import json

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
