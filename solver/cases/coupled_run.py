"""The run of an oscillating-flow case: a settled bed under the oscillating liquid flow.

Called by :func:`solver.cases.worker.run_worker` on every rank for ``kind =
"oscillating-flow"``. Order of work, so that a bad case writes nothing:

1. rank 0 checks the output directory (or, with ``--resume``, the checkpoint);
2. the settled bed comes from the cache or is settled now, DEM only, on all ranks
   (:mod:`solver.cases.beds`); a mix that does not fit is a case error (exit 2);
3. the coupled model is built (:func:`solver.cases.setup.build_coupled_model`), the bed
   restored into it, the liquid at rest; t = 0 when the drive starts;
4. the time loop (:class:`CoupledRun`): progress (t/T, steps per second, ETA), the
   segregation metrics appended to ``metrics.zarr`` every ``run.metrics_interval``,
   particle snapshots to ``particles.h5`` and, with the liquid's fields, to
   ``snapshots.h5`` (+ ``snapshots.xmf`` for ParaView), the cooperative signal check, and
   checkpoints
   (particles gathered; each rank's liquid and coupling state, restorable on the same
   rank count);
5. at the end: the final metrics and snapshot, ``summary.json`` with the wall time by
   phase, and the figures (``segsim plot``).

With ``--resume`` the run continues from ``checkpoint.h5``: the metrics store and the
snapshot file are cut back to what the checkpoint had written, so the finished outputs
equal those of an uninterrupted run on the same rank count.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import solver
from solver.cases import worker as W
from solver.cases.schema import CaseSpec
from solver.model import ModelState
from solver.parallel.comm import Communicator

#: Seconds of wall time between progress-bar updates (at most; checked every step).
PROGRESS_EVERY = 0.5
#: Particles and the liquid's fields at the snapshot times, with ``snapshots.xmf``.
FIELD_SNAPSHOTS = "snapshots.h5"
#: How far the run is (t/T, steps per second, ETA), rewritten while it runs.
PROGRESS = "progress.json"
#: Seconds of wall time between rewrites of :data:`PROGRESS` (at least).
PROGRESS_FILE_EVERY = 1.0


class _Progress:
    """tqdm bar on rank 0: t/T of the target, steps per second and the ETA; the same in
    ``OUT/progress.json`` (:data:`PROGRESS`), for whoever follows the run from outside
    (a sweep, the service)."""

    def __init__(self, out_dir: Path | None, target_periods: float, period: float):
        self.bar = None
        self.path = None if out_dir is None else out_dir / PROGRESS
        self.period = period
        if out_dir is not None:
            from tqdm import tqdm

            self.bar = tqdm(total=target_periods, file=sys.stderr, unit="T",
                            mininterval=PROGRESS_EVERY, dynamic_ncols=True,
                            bar_format="{l_bar}{bar}| t/T {n:.2f}/{total:.2f} "
                                       "[{elapsed}<{remaining}{postfix}]")
        self._t0 = time.perf_counter()
        self._steps0: int | None = None
        self._written = -math.inf
        self._start = 0.0

    def update(self, t: float, steps: int) -> None:
        if self.bar is None:
            return
        now = time.perf_counter()
        if self._steps0 is None:
            self._steps0, self._t0, self._start = steps, now, t / self.period
        rate = (steps - self._steps0) / max(now - self._t0, 1e-9)
        self.bar.set_postfix_str(f"{rate:.1f} steps/s", refresh=False)
        self.bar.update(min(t / self.period, self.bar.total) - self.bar.n)
        if now - self._written >= PROGRESS_FILE_EVERY:
            self._written = now
            # periods per second of wall time since this start (a resumed run counts
            # from its checkpoint)
            speed = (self.bar.n - self._start) / max(now - self._t0, 1e-9)
            eta = (self.bar.total - self.bar.n) / speed if speed > 0 else None
            from solver.io import snapshots as snap

            snap.write_json_atomic(self.path, {
                "time_s": t, "t_over_T": t / self.period, "target_t_over_T": self.bar.total,
                "steps": steps, "steps_per_s": rate, "eta_s": eta,
                "updated_unix": time.time()})

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _wrapped_positions(data: dict[str, np.ndarray], x0: float, length: float) -> np.ndarray:
    pos = np.array(data["pos"], dtype=float)
    pos[:, 0] = np.mod(pos[:, 0] - x0, length)
    return pos


def run_coupled(spec: CaseSpec, case_path: str, grid, out_dir: Path, comm: Communicator,
                resume: bool, ctx: W.RunContext, stop: W.StopRequest,
                wall_start: float) -> int:
    """Steps 1–3 of the module docstring, then :meth:`CoupledRun.execute`; exit code."""
    from solver.cases import beds, setup
    from solver.io import checkpoint as ckpt

    rank = comm.Get_rank()
    verdict = W.start_on_rank0(comm, out_dir, spec, case_path, resume)
    if verdict[0] == "invalid":
        W._rank0_print(comm, verdict[1])
        return W.EXIT_INVALID
    meta: dict[str, Any] | None = None
    if resume:
        state, meta = verdict[1] if rank == 0 else (None, None)
        meta = comm.bcast(meta, root=0)
        if meta.get("ranks") != comm.Get_size():
            W._rank0_print(comm, f"{W.label(case_path)}: --resume: the checkpoint was written on "
                                 f"{meta.get('ranks')} rank(s); a coupled run resumes on the "
                                 "same rank count (its liquid state is per rank)")
            return W.EXIT_INVALID
        rank_states = ckpt.read_rank_states(out_dir / ckpt.CHECKPOINT) if rank == 0 else None
        mine = comm.scatter(rank_states, root=0)
        particles = comm.bcast(state, root=0)
    else:
        try:
            bed, cached = beds.settled_bed(spec, grid, comm)
        except ValueError as exc:   # the mix does not fit (insertion), every rank alike
            W._rank0_print(comm, f"{W.label(case_path)}: species: {exc}")
            return W.EXIT_INVALID
        W._rank0_print(comm, f"segsim: settled bed {'from the cache' if cached else 'made'}"
                             f" ({beds.cache_dir()})")
        particles = comm.bcast(bed, root=0)
    ctx.out_dir, ctx.case = out_dir, spec.case.name
    try:
        model = setup.build_coupled_model(spec, grid, comm)
    except ValueError as exc:
        W._rank0_print(comm, f"{W.label(case_path)}: {exc}")
        return W.EXIT_INVALID
    ctx.model = model
    if resume:
        model.restore(ModelState(particles.time, particles.step_count, particles=particles,
                                 liquid=mine["liquid"], coupling=mine["coupling"]))
        ctx.checkpoint_time = float(meta["time"])
    else:
        model.particles.restore(particles)
    del particles
    return CoupledRun(spec, case_path, model, out_dir, comm, ctx, stop, meta).execute(
        wall_start)


class CoupledRun(W.RunBase):
    """The time loop of an oscillating-flow case and its outputs (rank 0 writes).

    Callbacks, in this order at an event: ``progress``, ``metrics`` (``metrics.zarr``),
    ``snapshot`` (``particles.h5``), ``signals``; then, if the run goes on, ``checkpoint``.
    """

    def __init__(self, spec: CaseSpec, case_path: str, model, out_dir: Path,
                 comm: Communicator, ctx: W.RunContext, stop: W.StopRequest,
                 resume_meta: dict[str, Any] | None):
        from solver.diagnostics import segregation as seg
        from solver.grid.walls import periodic_extent
        from solver.io import errors
        from solver.io import snapshots as snap
        from solver.io.metrics import MetricsWriter
        from solver.simulation import Simulation, StepInterval, TimeInterval

        super().__init__(spec, model, out_dir, comm, ctx, stop, resume_meta)
        self.period = float(spec.period)
        self.x0, self.length = periodic_extent(model.grid)
        self.diameters = np.array([s.diameter for s in spec.species])
        self.radius = 0.5 * spec.geometry.pipe_diameter
        self.initial = (None if not self.resumed or self.rank != 0
                        else np.asarray(json.loads(self.meta["initial_distribution"])))
        self.snapshots = self.fields = self.metrics = None
        if self.rank == 0 and self.resumed:
            self.snapshots = snap.SnapshotWriter.resume(out_dir, int(self.meta["n_snapshots"]),
                                                        model.time)
            self.fields = snap.SnapshotWriter.resume(out_dir, int(self.meta["n_snapshots"]),
                                                     model.time, name=FIELD_SNAPSHOTS)
            self.metrics = MetricsWriter.resume(out_dir, int(self.meta["n_metrics"]))
            errors.remove_error(out_dir)
        elif self.rank == 0:
            from solver.cases import run as run_mod

            run_mod.prepare_output_dir(out_dir, case_path)
            attrs = self.snapshot_attrs(model.particles.dt, period=self.period)
            self.snapshots = snap.SnapshotWriter(out_dir, attrs)
            self.fields = snap.SnapshotWriter(out_dir, attrs, name=FIELD_SNAPSHOTS,
                                              grid_nodes=model.grid.nodes)
            bin_width = float(self.diameters.max())
            self.metrics = MetricsWriter(
                out_dir, species=[s.name for s in spec.species],
                species_diameter=self.diameters, pipe_diameter=spec.geometry.pipe_diameter,
                pipe_length=self.length,
                band=seg.band_centres(self.radius),
                x=seg.axial_bin_centres(self.length, bin_width),
                case=spec.model_dump(mode="json"), period=self.period,
                attrs={"band_width": seg.BAND_WIDTH, "bin_width": bin_width})
        self.metrics_every = spec.run.metrics_interval or self.period / 20.0
        self.sim = Simulation(model, spec.target_time)
        self.sim.add_callback("progress", self._progress, StepInterval(1))
        self.sim.add_callback("metrics", self._metrics, TimeInterval(self.metrics_every))
        self.sim.add_callback("snapshot", self._snapshot,
                              TimeInterval(spec.run.snapshot_interval))
        self.sim.add_callback("signals", self._signals, StepInterval(10))
        self.sim.add_checkpoint("checkpoint", self._checkpoint,
                                TimeInterval(spec.run.checkpoint_interval))
        if self.resumed:
            self.sim.restore_loop(json.loads(self.meta["loop_state"]))
        self.last_snapshot = float(self.meta.get("last_snapshot", math.nan))
        self.last_metrics = float(self.meta.get("last_metrics", math.nan))
        self.bar = _Progress(out_dir if self.rank == 0 else None,
                             spec.target_time / self.period, self.period)
        self.output_time = 0.0   # s in metrics, snapshots, checkpoints and figures

    # -- callbacks (collective) ---------------------------------------------------------
    def _progress(self, sim: Any) -> None:
        self.bar.update(self.model.time, self.model.step_count)

    def _metrics(self, sim: Any = None) -> None:
        from solver.diagnostics import segregation as seg

        t0 = time.perf_counter()
        self._write_metrics(seg)
        self.output_time += time.perf_counter() - t0

    def _write_metrics(self, seg: Any) -> None:
        model = self.model
        data = model.particles.gather()
        self.last_metrics = model.time
        if self.metrics is None:
            return
        pos = _wrapped_positions(data, self.x0, self.length)
        m = seg.segregation_metrics(pos, data["species"], self.diameters, self.radius,
                                    self.length, initial=self.initial)
        if self.initial is None:
            self.initial = m["distribution"]
        self.metrics.append(model.time, m)

    def _snapshot(self, sim: Any = None) -> None:
        t0 = time.perf_counter()
        model = self.model
        data = model.particles.gather()
        liquid = self._liquid_fields()
        self.last_snapshot = model.time
        if self.snapshots is not None:
            self.snapshots.write(model.time, model.step_count, data)
            self.fields.write(model.time, model.step_count, data, liquid)
        self.output_time += time.perf_counter() - t0

    def _liquid_fields(self) -> dict[str, np.ndarray]:
        """The liquid's node fields on the whole grid, the closing plane included
        (collective): (n_axial + 1, nj, nk) scalars, (..., 3) velocity."""
        liquid = self.model.liquid
        own = liquid.g.owned
        ex = liquid.ex
        fields = {"velocity": np.moveaxis(liquid.u[:, own], 0, -1),
                  "pressure": liquid.p[own], "liquid_fraction": liquid.liquid_fraction[own]}
        if liquid.turbulent:
            fields.update(k=liquid.k[own], epsilon=liquid.eps[own])
        out = {}
        for name, a in fields.items():
            whole = ex.gather(np.ascontiguousarray(a))
            out[name] = np.concatenate([whole, whole[:1]])   # plane n is plane 0
        return out

    def _checkpoint(self, sim: Any) -> None:
        t0 = time.perf_counter()
        self._write_checkpoint(sim)
        self.output_time += time.perf_counter() - t0

    def _write_checkpoint(self, sim: Any) -> None:
        from solver.io import checkpoint as ckpt

        state = self.model.state()
        mine = {"liquid": state.liquid, "coupling": state.coupling}
        every = self.comm.gather(mine, root=0)
        if self.rank != 0:
            return
        ckpt.write_checkpoint(self.out_dir / ckpt.CHECKPOINT, state.particles, {
            "case_name": self.spec.case.name, "case_physics": self.physics_json,
            "case_hash": self.physics_hash, "dt": self.model.dt,
            "ranks": self.comm.Get_size(), "n_snapshots": self.snapshots.count,
            "n_metrics": self.metrics.count, "last_snapshot": self.last_snapshot,
            "last_metrics": self.last_metrics,
            "initial_distribution": json.dumps(np.asarray(self.initial).tolist()),
            "loop_state": json.dumps(sim.loop_state()),
        }, rank_states=every)
        self.ctx.checkpoint_time = self.model.time

    # -- the run ---------------------------------------------------------------------------
    def execute(self, wall_start: float) -> int:
        """Run the loop, then the final outputs and ``summary.json``; the exit code."""
        from solver.io import errors

        model = self.model
        step0, t0 = model.step_count, model.time
        try:
            if not self.resumed:
                self._metrics()
                self._snapshot()
            loop_start = time.perf_counter()
            self.stop.cooperative = True
            reason = self.sim.run()
            self.stop.cooperative = False
            loop_time = time.perf_counter() - loop_start
            if not self.interrupted:
                if abs(model.time - self.last_metrics) > 0.5 * model.dt:
                    self._metrics()
                if abs(model.time - self.last_snapshot) > 0.5 * model.dt:
                    self._snapshot()
                n_total = model.n_particles
                timers = self._timers()
        except BaseException:
            self.stop.cooperative = False
            self._close(complete=False)
            raise
        finally:
            self.bar.close()
        if self.interrupted:
            self._close(complete=False)
            return W._interrupted(self.comm, self.ctx, self.stop, errors)
        if self.rank != 0:
            return W.EXIT_OK
        self._close(complete=True)
        self._summary(reason, n_total, step0, t0, loop_time, wall_start, timers)
        return W.EXIT_OK

    def _timers(self) -> dict[str, float]:
        """Wall time by phase (s), the largest over the ranks (collective; on rank 0)."""
        mine = dict(self.model.coupling.timers) if self.model.coupling is not None else {}
        mine["output"] = self.output_time
        every = self.comm.gather(mine, root=0)
        if every is None:
            return {}
        return {k: max(t.get(k, 0.0) for t in every) for k in sorted(mine)}

    def _close(self, complete: bool) -> None:
        if self.snapshots is not None:
            self.snapshots.close(complete=complete)
            self.fields.close(complete=complete)
        if self.metrics is not None:
            self.metrics.close(complete=complete)

    def _summary(self, reason: str, n_total: int, step0: int, t0: float, loop_time: float,
                 wall_start: float, timers: dict[str, float]) -> None:
        from solver.io import checkpoint as ckpt
        from solver.io import snapshots as snap

        model, spec = self.model, self.spec
        summary = {
            "case": spec.case.name, "kind": spec.case.kind,
            "segsim_version": solver.__version__, "ranks": self.comm.Get_size(),
            "n_particles": n_total,
            "species_counts": {s.name: s.count for s in spec.species},
            "time_simulated_s": model.time, "periods": model.time / self.period,
            "steps": model.step_count, "dt_liquid_s": model.dt,
            "dt_dem_s": model.particles.dt, "stop_reason": "end_time"
            if reason == "stop_time" else reason,
            "n_snapshots": self.snapshots.count, "n_metrics": self.metrics.count,
            "resumed_from": ({"time_s": t0, "step": step0} if self.resumed else None),
            "wall_time_s": time.perf_counter() - wall_start,
            "loop_time_s": loop_time,
            "phase_s": timers,
        }
        t0 = time.perf_counter()
        try:
            from solver.plot import plot_run

            figures = plot_run(self.out_dir)
            note = f"; {len(figures)} figures in {self.out_dir / 'figures'}"
        except Exception as exc:   # the run's results stand without its figures
            note = f"; the figures failed ({exc}): run segsim plot {self.out_dir}"
        summary["figures_s"] = time.perf_counter() - t0
        summary["wall_time_s"] = time.perf_counter() - wall_start
        snap.write_json_atomic(self.out_dir / snap.SUMMARY, summary)
        (self.out_dir / ckpt.CHECKPOINT).unlink(missing_ok=True)
        print(f"segsim: {spec.case.name}: {n_total} particles, t/T = "
              f"{model.time / self.period:.3g} in {summary['wall_time_s']:.1f} s on "
              f"{self.comm.Get_size()} rank(s); metrics in "
              f"{self.out_dir / 'metrics.zarr'}{note}", file=sys.stderr, flush=True)
