"""Run a sweep as a Dask task graph: beds, then the cases that start from them, then the
consolidated store and its figures.

The graph (docs/sweeps.md):

- one **bed task** (:func:`tasks.settle_bed_task`, 1 slot) per distinct settled bed that
  is not in the bed cache yet: the cases of one mix and density share it, whatever
  their period or drive;
- one **case task** (:func:`tasks.run_case_task`) per case not finished yet, depending on
  its bed task and asking for ``ranks`` units of the worker resource ``MPI_SLOTS``, so it
  is placed only on a worker that has that many slots free;
- the consolidated store, written region by region by this process as each case ends
  (zarr has no locks: one writer), and the figures once every case has ended.

Task keys are derived from the content addresses (``segsim-case-<id>``), so the same case
submitted twice to one scheduler is one task. A task that raises is retried
(``sweep.retries``); a worker that dies is replaced and its tasks rescheduled by the
scheduler (``distributed.scheduler.allowed-failures``); a retried case resumes from its
checkpoint. Ctrl-C asks every running case to stop (each keeps its last checkpoint), and
a second run of the sweep skips what finished and resumes the rest.

The output directory::

    DIR/sweep.toml   the sweep file          DIR/sweep.zarr   the consolidated store
    DIR/sweep.json   the last run's summary  DIR/figures/     segregation index per axis
    DIR/cases/<id>/  each case (tasks module)

and the settled beds in the one bed cache (:class:`Places`).
"""

from __future__ import annotations

import logging
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from solver.cases.schema import CaseError, dump_toml
from solver.io import snapshots as snap
from solver.sweep import store as S
from solver.sweep import tasks as T
from solver.sweep.spec import Sweep, SweepCase, load_sweep

#: The Dask worker resource that counts MPI ranks (docs/deploy.md).
SLOTS = "MPI_SLOTS"
#: Seconds the sweep waits, after Ctrl-C, for the running cases to stop.
STOP_WAIT = 120.0
SWEEP_COPY, SUMMARY = "sweep.toml", "sweep.json"


class SweepError(CaseError):
    """A sweep that cannot start here (its output directory, the cluster's slots)."""


@dataclass
class SweepResult:
    """What a run of a sweep did. ``states``: case id -> final state; ``bed_tasks`` and
    ``case_tasks``: tasks submitted; ``skipped``: cases found finished (not submitted)."""

    out_dir: Path
    states: dict[str, str]
    bed_tasks: int
    case_tasks: int
    skipped: int
    wall_s: float
    results: dict[str, dict[str, Any]] = field(default_factory=dict)
    interrupted: bool = False

    @property
    def counts(self) -> dict[str, int]:
        return {s: sum(v == s for v in self.states.values()) for s in S.STATES
                if any(v == s for v in self.states.values())}

    @property
    def ok(self) -> bool:
        return all(s == "finished" for s in self.states.values())


@dataclass(frozen=True)
class Places:
    """Where a sweep's cases and settled beds live: by default its cases inside its
    directory (``DIR/cases``) and its beds in the one cache of ``segsim run``, sweeps and
    the service (:func:`solver.cases.beds.cache_root`: ``$SEGSIM_CACHE``, else
    ``~/.cache/segsim``), so that a bed settled by any of them is settled once; a service
    shares one case directory between all its sweeps and single cases, so that a case is
    run once whoever asks for it."""

    cases: Path
    cache: Path

    @classmethod
    def inside(cls, out_dir: Path) -> Places:
        from solver.cases.beds import cache_root

        return cls(out_dir / "cases", cache_root().absolute())

    def case_dir(self, case_id: str) -> Path:
        return self.cases / case_id

    def bed_cached(self, key: str) -> bool:
        from solver.cases.beds import cache_dir

        return (cache_dir(self.cache) / f"{key}.h5").is_file()


def case_dir(out_dir: Path, case: SweepCase) -> Path:
    """The directory of ``case`` in a sweep directory of the default layout."""
    return Places.inside(out_dir).case_dir(case.case_id)


def submit_case(client, case: SweepCase, places: Places, retries: int,
                beds: dict[str, Any]):
    """Submit ``case`` on its ``case.ranks`` ranks (and its bed task, unless cached or
    already in ``beds``, which is updated): the case task's future, keyed
    ``segsim-case-<id>``."""
    toml = dump_toml(case.data)
    d = places.case_dir(case.case_id)
    (d / T.STOP).unlink(missing_ok=True)   # an old request
    d.mkdir(parents=True, exist_ok=True)
    (d / T.BED).write_text(case.bed_key, encoding="utf-8")   # whose settle to follow
    if case.bed_key not in beds and not places.bed_cached(case.bed_key):
        beds[case.bed_key] = client.submit(
            T.settle_bed_task, toml, str(places.cache),
            key=f"segsim-bed-{case.bed_key[:16]}", resources={SLOTS: 1}, retries=retries,
            pure=False)
    return client.submit(T.run_case_task, toml, str(places.case_dir(case.case_id)),
                         str(places.cache), case.ranks, beds.get(case.bed_key),
                         key=f"segsim-case-{case.case_id}", resources={SLOTS: case.ranks},
                         retries=retries, pure=False)


def local_cluster(cores: int | None = None):
    """A :class:`distributed.LocalCluster` sized to this machine: one worker process with
    a thread and an MPI slot per core (no dashboard)."""
    from distributed import LocalCluster

    cores = cores or os.cpu_count() or 1
    return LocalCluster(n_workers=1, threads_per_worker=cores, processes=True,
                        resources={SLOTS: cores}, dashboard_address=None,
                        silence_logs=logging.ERROR)


def _slots(client) -> list[float]:
    workers = client.scheduler_info(n_workers=-1)["workers"].values()
    return [float(w.get("resources", {}).get(SLOTS, 0)) for w in workers]


def _check_slots(client, sweep: Sweep, wait: float = 30.0) -> None:
    deadline = time.monotonic() + wait
    while not _slots(client) and time.monotonic() < deadline:
        time.sleep(0.2)
    slots = _slots(client)
    if not slots:
        raise SweepError(f"{sweep.source}: the scheduler has no workers (waited {wait:g} s)")
    if max(slots) < sweep.ranks:
        raise SweepError(f"{sweep.source}: sweep.ranks: cases need {sweep.ranks} MPI slots "
                         "(sweep.ranks, else the cases' run.ranks, else 2 capped at this "
                         f"machine's cores), but no worker has that many ({SLOTS} per "
                         f"worker: {sorted(slots)}); start workers with --resources "
                         f"{SLOTS}={sweep.ranks} or more, or lower sweep.ranks")


def prepare(sweep: Sweep, out_dir: Path) -> None:
    """Check ``out_dir`` (empty, or a previous run of this same sweep), copy the sweep file
    in and create the consolidated store if it is not there."""
    have = S.store_sweep_id(out_dir)
    if have is None and out_dir.is_dir() and any(out_dir.iterdir()) and not \
            (out_dir / SWEEP_COPY).is_file():
        raise SweepError(f"{sweep.source}: output: {out_dir} is not empty and holds no sweep; "
                         "give another --out")
    if have is not None and have != sweep.sweep_id:
        raise SweepError(f"{sweep.source}: output: {out_dir} holds another sweep "
                         f"({have}, this one is {sweep.sweep_id}); give another --out")
    out_dir.mkdir(parents=True, exist_ok=True)
    snap.write_text_atomic(out_dir / SWEEP_COPY, sweep.text)
    if have is None:
        S.create_store(out_dir, sweep)


def progress_parts(running: dict[str, Path], cache: Path) -> list[str]:
    """What a sweep's progress bar shows beside its count of cases done: each settle of a
    bed going on, once per bed, from its progress file (``bed 3fa2c1 settling
    0.12/0.30s``), then how far each running case is, from its ``progress.json``
    (``8d0e44 1.20/5.60T``). ``running``: case id -> case directory of the cases not
    ended; ``cache``: the bed cache."""
    import json

    from solver.cases.beds import settle_progress

    settles: dict[str, str] = {}
    parts = []
    for cid, d in list(running.items()):
        key = T.bed_of(d)
        if key is not None and key not in settles:
            p = settle_progress(key, cache)
            if p is not None:
                done = (f" {p['time_s']:.2f}/{p['target_time_s']:.2f}s"
                        if "time_s" in p else "")
                settles[key] = f"bed {key[:6]} settling{done}"
        try:
            p = json.loads(T.run_dir(d).progress.read_text(encoding="utf-8"))
            if p.get("t_over_T") is None:   # a steady drive has no period
                parts.append(f"{cid[:6]} {p['time_s']:.2f}/{p['target_time_s']:.2f}s")
            else:
                parts.append(f"{cid[:6]} {p['t_over_T']:.2f}/{p['target_t_over_T']:.2f}T")
        except (OSError, ValueError, KeyError):
            continue
    return [*settles.values(), *parts]


class _Follow:
    """Progress on stderr: cases done of all, beds being settled and t/T of each running
    case (:func:`progress_parts`), redrawn every ``every`` seconds by a daemon thread."""

    def __init__(self, enabled: bool, total: int, running: dict[str, Path], cache: Path,
                 every: float = 2.0):
        self.running, self.cache, self.every, self.bar = running, cache, every, None
        self._stop = threading.Event()
        if enabled and total:
            from tqdm import tqdm

            self.bar = tqdm(total=total, file=sys.stderr, unit="case", dynamic_ncols=True,
                            desc="sweep")
            threading.Thread(target=self._loop, daemon=True, name="sweep-progress").start()

    def _loop(self) -> None:
        while not self._stop.wait(self.every):
            if self.bar is not None:
                parts = progress_parts(self.running, self.cache)
                self.bar.set_postfix_str(" ".join(parts[:4]), refresh=True)

    def done(self, line: str) -> None:
        if self.bar is not None:
            self.bar.write(line, file=sys.stderr)
            self.bar.update(1)

    def close(self) -> None:
        self._stop.set()
        if self.bar is not None:
            self.bar.close()


def _label(case: SweepCase) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in case.values.items())


def run_sweep(sweep: Sweep | str | os.PathLike[str], out_dir: str | os.PathLike[str],
              client=None, *, progress: bool = True, worker_wait: float = 30.0,
              places: Places | None = None) -> SweepResult:
    """Run every case of ``sweep`` that has not finished in ``out_dir``; fill its store.

    Parameters
    ----------
    sweep : a :class:`Sweep`, or the path of a sweep file
    out_dir : the sweep's directory (module docstring); a previous run of the same sweep
        there is continued
    client : a ``distributed.Client``; None starts a :func:`local_cluster` for the run
    progress : draw the progress bar on stderr
    worker_wait : seconds to wait for a first worker (on a batch system, the workers'
        jobs may sit in the queue for a while)
    places : where the cases and the beds live (default: inside ``out_dir``)

    Raises
    ------
    CaseError
        an invalid sweep file, or one that cannot run here (:class:`SweepError`); nothing
        is written then.
    KeyboardInterrupt
        is not raised: a Ctrl-C stops the running cases (resumable) and the result says
        ``interrupted``.

    A local cluster is started only if some case is left to run.
    """
    t_start = time.perf_counter()
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    out = Path(out_dir).absolute()
    places = places or Places.inside(out)
    prepare(sweep, out)
    states: dict[str, str] = {}
    results: dict[str, dict[str, Any]] = {}
    todo: list[SweepCase] = []
    for case in sweep.cases:
        d = places.case_dir(case.case_id)
        if T.case_state(d) == "finished" and T.same_case(d, dump_toml(case.data)):
            result = {"host": "", **T.finished_result(d)}
            S.write_case(out, case, result, T.run_dir(d).metrics)
            states[case.case_id], results[case.case_id] = "finished", result
        else:
            todo.append(case)
    own = None
    if client is None and todo:
        from distributed import Client

        own = local_cluster()
        client = Client(own)
    try:
        if todo:
            _check_slots(client, sweep, worker_wait)
        bed_tasks, interrupted = _run(sweep, out, places, client, todo, states, results,
                                      progress)
    finally:
        if own is not None:
            client.close()
            own.close()
    figures: list[str] = []
    if not interrupted:
        try:
            from solver.plot import plot_sweep

            figures = [str(p) for p in plot_sweep(out)]
        except Exception as exc:   # the store stands without its figures
            print(f"segsim sweep: the figures failed ({exc}): run segsim plot {out}",
                  file=sys.stderr)
    result = SweepResult(out, states, bed_tasks, len(todo), len(sweep.cases) - len(todo),
                         time.perf_counter() - t_start, results, interrupted)
    snap.write_json_atomic(out / SUMMARY, {
        "sweep": sweep.name, "sweep_id": sweep.sweep_id, "cases": len(sweep.cases),
        "counts": result.counts, "bed_tasks": result.bed_tasks,
        "case_tasks": result.case_tasks, "skipped": result.skipped,
        "wall_s": result.wall_s, "interrupted": interrupted, "figures": figures,
        "case_wall_s": {cid: r.get("run_wall_s") for cid, r in results.items()}})
    return result


def _run(sweep: Sweep, out: Path, places: Places, client, todo: list[SweepCase],
         states: dict[str, str], results: dict[str, dict[str, Any]], progress: bool
         ) -> tuple[int, bool]:
    """Submit the graph of the cases ``todo`` and collect them as they end; returns (bed
    tasks submitted, interrupted)."""
    from distributed import as_completed

    beds: dict[str, Any] = {}
    futures = {submit_case(client, case, places, sweep.retries, beds): case
               for case in todo}
    if not futures:
        return len(beds), False
    running = {c.case_id: places.case_dir(c.case_id) for c in todo}
    follow = _Follow(progress, len(todo), running, places.cache)
    interrupted = False
    try:
        # the client's loop: it need not be the process's default client (the service's
        # is not)
        for fut in as_completed(list(futures), loop=client.loop):
            _collect(out, places, futures[fut], fut, states, results, running, follow)
    except KeyboardInterrupt:
        interrupted = True
        left = [c for c in futures.values() if c.case_id not in states]
        for case in left:
            T.request_stop(places.case_dir(case.case_id), "stop")
        follow.done(f"segsim sweep: interrupted; stopping {len(left)} case(s), each keeps "
                    "its last checkpoint ...")
        # The case directories, not the futures, say when the runs have stopped: the
        # cluster may be going down under the same Ctrl-C.
        deadline = time.monotonic() + STOP_WAIT
        while any(T.is_running(places.case_dir(c.case_id)) for c in left) and \
                time.monotonic() < deadline:
            time.sleep(T.POLL)
        for fut, case in futures.items():
            if case.case_id in states:
                continue
            fut.cancel()
            d = places.case_dir(case.case_id)
            if T.case_state(d) == "finished":   # just before the stop
                result = {"host": "", **T.finished_result(d)}
            else:
                result = {"state": "interrupted", "reason": "the sweep was interrupted"}
            S.write_case(out, case, result, T.run_dir(d).metrics)
            states[case.case_id], results[case.case_id] = result["state"], result
    finally:
        follow.close()
    return len(beds), interrupted


def _collect(out: Path, places: Places, case: SweepCase, fut, states: dict[str, str],
             results: dict[str, dict[str, Any]], running: dict[str, Path],
             follow: _Follow) -> None:
    """Take one ended case task: its result (or the error it raised after its retries)
    into the store."""
    try:
        result = fut.result()
    except Exception as exc:
        result = {"state": "failed", "reason": f"{type(exc).__name__}: {exc}"}
    d = places.case_dir(case.case_id)
    metrics = T.run_dir(d).metrics if result.get("state") == "finished" else None
    S.write_case(out, case, result, metrics)
    states[case.case_id], results[case.case_id] = result["state"], result
    running.pop(case.case_id, None)
    why = f": {result.get('reason')}" if result.get("reason") else ""
    wall = result.get("run_wall_s")
    took = f" in {wall:.1f} s" if wall else ""
    follow.done(f"case {case.case_id} ({_label(case)}) {result['state']}{took}{why}")
