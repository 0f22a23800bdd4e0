"""What a sweep's progress bar shows beside its count: a bed being settled, once however
many cases wait for it, and the running cases' t/T (solver.sweep.runner.progress_parts)."""

from __future__ import annotations

import fcntl
import json
import os

from solver.cases.beds import SETTLING, cache_dir
from solver.sweep import tasks as T
from solver.sweep.runner import progress_parts


def test_the_bar_shows_a_bed_being_settled_and_the_running_cases(tmp_path):
    cache = tmp_path / "cache"
    beds = cache_dir(cache)
    beds.mkdir(parents=True)
    key = "3fa2c1" + "0" * 58
    running = {}
    for cid in ("a1aaaa", "b2bbbb"):   # two cases of one bed
        d = tmp_path / "cases" / cid
        d.mkdir(parents=True)
        (d / T.BED).write_text(key)
        running[cid] = d
    (beds / f"{key}.progress.json").write_text(json.dumps(
        {"state": SETTLING, "time_s": 0.12, "target_time_s": 0.3}))
    assert progress_parts(running, cache) == []   # a progress file nobody holds: stale
    fd = os.open(beds / f"{key}.lock", os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)             # as the settling process holds it
        assert progress_parts(running, cache) == ["bed 3fa2c1 settling 0.12/0.30s"]
        out = T.run_dir(running["b2bbbb"]).path
        out.mkdir()
        (out / "progress.json").write_text(json.dumps({"t_over_T": 1.2,
                                                       "target_t_over_T": 5.6}))
        assert progress_parts(running, cache) == ["bed 3fa2c1 settling 0.12/0.30s",
                                                  "b2bbbb 1.20/5.60T"]
    finally:
        os.close(fd)
    assert progress_parts(running, cache) == ["b2bbbb 1.20/5.60T"]
