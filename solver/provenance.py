"""What a cached result was computed by: a digest of the solver's own source.

The version number alone does not change while the code does (in development, or a local
fix), so a settled bed or a finished sweep case computed by other code would be taken
for this code's. Cache keys and case ids therefore include a digest of the source files
that compute them; any edit to those files makes new keys.
"""

from __future__ import annotations

import hashlib
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parent


@cache
def source_digest(*parts: str) -> str:
    """sha256 (16 hex digits) of the ``.py`` files under ``solver/<part>`` for each part
    (a package directory or a module file), in sorted order, paths included."""
    h = hashlib.sha256()
    for part in parts:
        p = ROOT / part
        files = sorted(p.rglob("*.py")) if p.is_dir() else [p]
        for f in files:
            h.update(str(f.relative_to(ROOT)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


#: The source a settled bed depends on: the grid (its walls), the DEM, the bed's set-up.
BED_SOURCE = ("grid", "dem", "cases/beds.py", "cases/setup.py", "cases/schema.py")
#: The source a case's results depend on: all of the solver but the service-side layers.
CASE_SOURCE = ("grid", "dem", "fluid", "coupling", "diagnostics", "io", "parallel",
               "cases", "model.py", "simulation.py", "reference.py")
