"""The reference case at full size reproduces the paper's vertical-distribution findings
(docs/reference-case.md). Slow: about a minute on 2 cores with the bed cached, two
without.

The thresholds are the paper's findings as signs, with margins well inside what every seed
gave at the default amplitude (docs/reference-case.md, "How robust the trend is": S +11.9
to +13.8 points in 1-6 mm, L +6.4 to +7.9 above 9 mm, the index +0.44 to +0.50, the top
view's L share +13 to +14 points), so that a run that loses the trend fails and seed-to-seed
scatter does not.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from solver.io.metrics import read_metrics

pytestmark = [pytest.mark.slow, pytest.mark.mpi, pytest.mark.validation]


def test_large_grains_rise_and_small_ones_sink(tmp_path):
    out = tmp_path / "ref"
    proc = subprocess.run([sys.executable, "-m", "solver.cli", "run", "oscillating_pipe",
                           "--out", str(out)], capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = read_metrics(out / "metrics.zarr")
    assert m["species"] == ["S", "L"]
    change = m["distribution_change"][-1]          # (species, band), percentage points
    band_mm = m["band"] * 1e3
    s_low = change[0, (band_mm > 1) & (band_mm < 6)].sum()
    s_high = change[0, (band_mm > 6) & (band_mm < 12)].sum()
    l_high = change[1, band_mm > 9].sum()
    assert s_low > 5.0 and s_high < -5.0           # S: up in 1-6 mm, down in 6-12 mm
    assert l_high > 3.0                            # L: up above 9 mm
    assert m["mean_height"][-1, 1] > m["mean_height"][0, 1]    # L rises
    assert m["mean_height"][-1, 0] < m["mean_height"][0, 0]    # S sinks
    si = m["segregation_index"]
    assert si[-1] - si[0] > 0.25
    visible_l = m["visible_fraction"][:, 1]
    assert visible_l[-1] - visible_l[0] > 0.05     # L comes to the surface
