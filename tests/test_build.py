"""solver/build.py: the DEM kernels are built with fastmath and cached unless
SEGSIM_FASTMATH=0, and a strict build is told apart wherever a result records what made it
(its provenance, its bed's cache key)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

PROBE = """
import json
from solver import build
from solver.dem import kernels
from solver.provenance import provenance
from solver.cases.beds import bed_key
from solver.cases.run import resolve_case_path
from solver.cases.schema import load_case
spec = load_case(resolve_case_path("oscillating_pipe"))
print(json.dumps({"fastmath": build.FASTMATH, "cache": build.CACHE,
                  "step": kernels.step.targetoptions.get("fastmath"),
                  "step_cached": kernels.step._cache.__class__.__name__,
                  "provenance": provenance()["dem_fastmath"], "bed": bed_key(spec)}))
"""


def _probe(value: str | None) -> dict:
    env = dict(os.environ)
    env.pop("SEGSIM_FASTMATH", None)
    if value is not None:
        env["SEGSIM_FASTMATH"] = value
    done = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_fastmath_and_the_cache_unless_asked_otherwise():
    default, strict = _probe(None), _probe("0")
    assert default["fastmath"] and default["cache"] and default["step"] is True
    assert default["provenance"] is True and default["step_cached"] != "NullCache"
    assert not strict["fastmath"] and not strict["cache"] and not strict["step"]
    assert strict["provenance"] is False and strict["step_cached"] == "NullCache"
    # a strict build's bed is a bed of its own; SEGSIM_FASTMATH=1 is the default build
    assert strict["bed"] != default["bed"]
    assert _probe("1")["bed"] == default["bed"]
