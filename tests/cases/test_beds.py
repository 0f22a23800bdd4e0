"""Settled beds: the same bed whatever the rank count that first needed it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from tiny_case import TINY_FLOW

from solver.io.checkpoint import read_checkpoint
from solver.parallel.launch import run_mpi


@pytest.mark.mpi
def test_bed_is_the_same_settled_from_one_or_two_ranks(tmp_path):
    # A sweep's bed task settles on one slot and its cases then run on N ranks with the
    # same key, so the bed must not depend on who settled it. Settled on N ranks it
    # would differ at round-off (the order of the force sums): it is settled on rank 0
    # alone. Bitwise, since both are the same computation.
    case = tmp_path / "bed.toml"
    case.write_text(TINY_FLOW)
    states, keys = [], []
    for ranks in (1, 2):
        cache = tmp_path / f"cache{ranks}"
        out = run_mpi(["solver.cases.beds", str(case)], ranks, timeout=600,
                      env={"SEGSIM_CACHE": str(cache)})
        info = json.loads(out.stdout.strip().splitlines()[-1])
        assert info["cached"] is False
        keys.append(info["key"])
        states.append(read_checkpoint(cache / "beds" / f"{info['key']}.h5")[0])
    assert keys[0] == keys[1]
    a, b = (s.fields for s in states)
    assert a["pos"].shape == (90, 3)
    for name in ("gid", "species", "pos", "partner_n", "partner_hist", "slot_hist"):
        assert np.array_equal(a[name], b[name]), name


@pytest.mark.mpi
def test_two_settles_of_one_bed_at_once_settle_it_once_and_report_it(tmp_path):
    """Two processes that need the same bed at once (a sweep's bed task and a segsim run,
    say): one settles it, holding its lock, with its progress on file for whoever follows
    it (settle_progress); the other waits for it and takes the cached bed."""
    import threading
    import time

    from solver.cases.beds import SETTLING, bed_key, settle_progress
    from solver.cases.schema import parse_case
    from tests.cases.tiny_case import tiny_case

    case = tmp_path / "bed.toml"
    case.write_text(TINY_FLOW)
    cache = tmp_path / "cache"
    key = bed_key(parse_case(tiny_case()))
    assert settle_progress(key, cache) is None                 # nothing settles yet
    outs: list = []

    def settle() -> None:
        outs.append(run_mpi(["solver.cases.beds", str(case)], 1, timeout=600,
                            env={"SEGSIM_CACHE": str(cache)}))

    both = [threading.Thread(target=settle) for _ in range(2)]
    for t in both:
        t.start()
    seen = []
    while any(t.is_alive() for t in both):
        p = settle_progress(key, cache)
        if p is not None:
            seen.append(p)
        time.sleep(0.1)
    for t in both:
        t.join()
    infos = sorted(json.loads(o.stdout.strip().splitlines()[-1])["cached"] for o in outs)
    assert infos == [False, True]                              # settled once
    assert seen and all(p["state"] == SETTLING for p in seen)
    assert any(p.get("target_time_s") == 0.3 for p in seen)    # bed.max_time of the case
    assert settle_progress(key, cache) is None                 # done: nothing reported
    assert sorted(p.name for p in (cache / "beds").iterdir()) == [f"{key}.h5", f"{key}.lock"]
