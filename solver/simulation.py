"""The time loop: a Model advanced to a stop time, with callbacks on schedules.

In the spirit of Oceananigans' ``Simulation``: the :class:`Model` knows how to take steps
and what its state is; the :class:`Simulation` owns the clock of events around it —
output writers, progress, checkpoints, stop conditions — each a :class:`Callback` on a
:class:`TimeInterval` or :class:`StepInterval` schedule. Between two events the model is
advanced by one ``advance(n)`` call, so a compiled multi-step kernel runs uninterrupted.

Order at an event (every rank runs the same events in the same order, so a callback may
make collective calls): the callbacks in the order they were added; then, unless one of
them stopped the run or the stop time is reached, the checkpoint callbacks. A checkpoint
therefore always means "the loop goes on from here", and a run resumed from it meets the
same events at the same steps as the uninterrupted run: every schedule is on the absolute
model time or step, and :meth:`Simulation.loop_state` / :meth:`Simulation.restore_loop`
carry what the schedules remember.

Outputs (:class:`Output`: snapshot files, the metrics store, progress) are participants
like the callbacks, in the same order, with three more duties the Simulation carries out
for them, as Oceananigans' output writers have: the initial output at the start of a fresh
run, the final output when the run ends (unless the last write was at that time), and
their own state in :meth:`Simulation.loop_state` (e.g. how many snapshots they wrote), so
that a resumed run writes on where the checkpoint left off. :meth:`Simulation.close`
closes them, complete or not.

One ``advance(n)`` call takes at most ``max_steps`` steps: between two calls signal
handlers and watchdog threads run (compiled code holds the interpreter), so a bound keeps a
run responsive however small its time step.

With :attr:`Simulation.checkpoint_at_end` a run that reaches its stop time also takes its
checkpoints there, before the final outputs, as a longer run would at that step (its
schedules advanced past it, the final outputs not in its state): the run can then be
extended, resuming from the end as from any checkpoint.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol


class Model(Protocol):
    """What a Simulation needs of a model (``solver.model`` builds the real ones)."""

    time: float         #: model time (s)
    step_count: int     #: steps taken since t = 0
    dt: float           #: the time step (s), fixed over a run

    def advance(self, n_steps: int) -> None:
        """Take ``n_steps`` steps of ``dt`` (collective over the model's ranks)."""


@dataclass
class TimeInterval:
    """Due at every multiple of ``interval`` (s) of the model time, to within dt/2."""

    interval: float

    def __post_init__(self) -> None:
        if not self.interval > 0.0:
            raise ValueError(f"schedule interval must be > 0 s, got {self.interval}")
        self.next = self.interval

    def steps_to_next(self, model: Model) -> int:
        return max(1, round((self.next - model.time) / model.dt))

    def due(self, model: Model) -> bool:
        if model.time < self.next - 0.5 * model.dt:
            return False
        while self.next <= model.time + 0.5 * model.dt:
            self.next += self.interval
        return True


@dataclass
class StepInterval:
    """Due every ``steps`` model steps."""

    steps: int

    def __post_init__(self) -> None:
        if self.steps < 1:
            raise ValueError(f"schedule interval must be >= 1 step, got {self.steps}")
        self.next = self.steps

    def steps_to_next(self, model: Model) -> int:
        return max(1, self.next - model.step_count)

    def due(self, model: Model) -> bool:
        if model.step_count < self.next:
            return False
        self.next = (model.step_count // self.steps + 1) * self.steps
        return True


Schedule = TimeInterval | StepInterval

#: Particle-steps one ``advance`` call of a particle model takes at most (about 0.4 s at the
#: DEM's 0.075 µs per particle-step here): signal handlers and watchdogs run between calls.
PARTICLE_STEPS_PER_CALL = 5_000_000

#: Why a run ended (summary.json ``stop_reason``; "stop_time" is the loop's own).
STOP_AT_REST, STOP_MAX_TIME, STOP_END_TIME, STOP_INTERRUPTED = (
    "at_rest", "max_time", "end_time", "interrupted")


class Output(Protocol):
    """A scheduled writer (:mod:`solver.outputs` has the real ones).

    ``write`` is collective (every rank calls it at the same step; rank 0 usually writes);
    ``state`` is JSON-able and says what a resumed run's writer needs (:meth:`restore`);
    ``close(complete)`` ends the file(s): complete only when the run finished.
    """

    schedule: Schedule

    def write(self, sim: Simulation) -> None: ...

    def state(self) -> dict[str, Any]: ...

    def restore(self, state: dict[str, Any]) -> None: ...

    def close(self, complete: bool) -> None: ...


@dataclass
class Callback:
    """``func(simulation)`` called whenever ``schedule`` is due; ``output`` when it is an
    :class:`Output`'s write (``initial`` / ``final``: also at the start and the end)."""

    func: Callable[[Simulation], None]
    schedule: Schedule
    output: Output | None = None
    initial: bool = False
    final: bool = False
    last_time: float = math.nan   #: model time (s) of the last write (outputs)


class Simulation:
    """Advance ``model`` until ``stop_time`` (s) or until a callback calls :meth:`stop`.

    Parameters
    ----------
    model : anything with ``time``, ``step_count``, ``dt`` and ``advance(n)``.
    stop_time : model time (s) at which the run ends.
    max_steps : the most steps one ``advance`` call takes (None: no bound).
    """

    def __init__(self, model: Model, stop_time: float, max_steps: int | None = None):
        if not stop_time > 0.0 or not math.isfinite(stop_time):
            raise ValueError(f"stop_time must be a finite time > 0 s, got {stop_time}")
        if max_steps is not None and max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        self.model = model
        self.stop_time = float(stop_time)
        self.max_steps = max_steps
        self.callbacks: dict[str, Callback] = {}
        self.checkpoints: dict[str, Callback] = {}
        self.stop_reason: str | None = None
        self.final_outputs = True
        self.resumed = False
        #: take the checkpoints at the stop time too (module docstring)
        self.checkpoint_at_end = False

    def add_callback(self, name: str, func: Callable[[Simulation], None],
                     schedule: Schedule) -> None:
        """Call ``func(self)`` on ``schedule`` (in the order added)."""
        self.callbacks[name] = Callback(func, schedule)

    def add_output(self, name: str, output: Output, initial: bool = True,
                   final: bool = True) -> None:
        """Write ``output`` on its schedule (in the order added, among the callbacks), at
        the start of a fresh run if ``initial`` and at the end if ``final``."""
        def write(sim: Simulation, cb_name: str = name) -> None:
            self.callbacks[cb_name].last_time = sim.model.time
            output.write(sim)

        self.callbacks[name] = Callback(write, output.schedule, output, initial, final)

    def add_checkpoint(self, name: str, func: Callable[[Simulation], None],
                       schedule: Schedule) -> None:
        """Call ``func(self)`` on ``schedule``, after the callbacks, only if the run goes on."""
        self.checkpoints[name] = Callback(func, schedule)

    @property
    def outputs(self) -> dict[str, Output]:
        return {n: cb.output for n, cb in self.callbacks.items() if cb.output is not None}

    def stop(self, reason: str, final_outputs: bool = True) -> None:
        """End the run after the current event (called from a callback); without
        ``final_outputs`` (an interrupted run) the end writes nothing."""
        self.stop_reason = reason
        self.final_outputs = final_outputs

    @property
    def time_left(self) -> float:
        return self.stop_time - self.model.time

    def _stop_time_reached(self) -> bool:
        return self.model.time >= self.stop_time - 0.5 * self.model.dt

    def run(self) -> str:
        """Run to the end; returns why it ended ("stop_time" or a callback's reason).

        A fresh run (not :attr:`resumed`) first writes its initial outputs; the end writes
        the final outputs whose last write was not at the end time (unless a callback
        stopped the run without them).
        """
        model = self.model
        everything = [*self.callbacks.values(), *self.checkpoints.values()]
        if not self.resumed:
            for cb in self.callbacks.values():
                if cb.initial:
                    cb.func(self)
        self.stop_reason = "stop_time" if self._stop_time_reached() else None
        while self.stop_reason is None:
            n = max(1, round(self.time_left / model.dt))
            for cb in everything:
                n = min(n, cb.schedule.steps_to_next(model))
            if self.max_steps is not None:
                n = min(n, self.max_steps)
            model.advance(n)
            for cb in self.callbacks.values():
                if cb.schedule.due(model):
                    cb.func(self)
            if self.stop_reason is None and self._stop_time_reached():
                self.stop_reason = "stop_time"
            if self.stop_reason is None:
                for cb in self.checkpoints.values():
                    if cb.schedule.due(model):
                        cb.func(self)
        if self.stop_reason == "stop_time" and self.checkpoint_at_end:
            for cb in self.checkpoints.values():
                cb.schedule.due(model)   # past this step, as in a run that goes on
                cb.func(self)
        if self.final_outputs:
            for cb in self.callbacks.values():
                if cb.final and not abs(model.time - cb.last_time) <= 0.5 * model.dt:
                    cb.func(self)
        return self.stop_reason

    def close(self, complete: bool) -> None:
        """Close every output (complete: the run finished); safe to call twice."""
        for output in self.outputs.values():
            output.close(complete)

    def loop_state(self) -> dict[str, Any]:
        """What the schedules remember (the next due time or step of each), by name, and
        what each output remembers (its state and last write time) under ``outputs``."""
        state: dict[str, Any] = {
            name: cb.schedule.next
            for name, cb in (*self.callbacks.items(), *self.checkpoints.items())}
        outputs = {name: {"state": cb.output.state(), "last_time": cb.last_time}
                   for name, cb in self.callbacks.items() if cb.output is not None}
        if outputs:
            state["outputs"] = outputs
        return state

    def restore_loop(self, state: dict[str, Any]) -> None:
        """Set the schedules and outputs from :meth:`loop_state` of a checkpointed run;
        the run is then :attr:`resumed` (no initial outputs)."""
        named = {**self.callbacks, **self.checkpoints}
        state = dict(state)
        outputs = state.pop("outputs", {})
        unknown = (set(state) - set(named)) | (set(outputs) - set(self.outputs))
        if unknown:
            raise ValueError(f"loop state names unknown callbacks: {sorted(unknown)}")
        for name, value in state.items():
            named[name].schedule.next = value
        for name, saved in outputs.items():
            named[name].output.restore(saved["state"])
            named[name].last_time = float(saved["last_time"])
        self.resumed = True


class AtRest:
    """Stop when the mean kinetic energy per particle falls below ``threshold`` (J), after
    the first five checks (the bed must have started to fall); ``threshold`` None: only
    report it. ``count``: the particle count it divides by (the count at the start).
    ``progress(t, steps, note)``: called after each check on every rank."""

    def __init__(self, model: Any, threshold: float | None, check_every: float,
                 count: int, progress: Callable[[float, int, str], None] | None = None):
        self.model, self.threshold, self.check_every = model, threshold, check_every
        self.count = max(1, int(count))
        self.progress = progress
        self.ke = math.nan

    def __call__(self, sim: Simulation) -> None:
        model = self.model
        self.ke = model.kinetic_energy() / self.count
        if self.progress is not None:
            note = f"KE/particle {self.ke:.2e} J"
            if self.threshold is not None:
                note += f" (at rest < {self.threshold:.1e})"
            self.progress(model.time, model.step_count, note)
        if (self.threshold is not None and self.ke < self.threshold
                and model.time > 5 * self.check_every):
            sim.stop(STOP_AT_REST)


def settle(model: Any, *, ke_per_particle: float, max_time: float = 2.0,
           check_every: float = 0.005,
           progress: Callable[[float, int, str], None] | None = None) -> float:
    """Run ``model`` (a Model, or a ``DemSystem``) until its mean kinetic energy per particle
    falls below ``ke_per_particle`` (J), checked every ``check_every`` s of steps, or for
    ``max_time`` s at most: the :class:`AtRest` stop condition in a :class:`Simulation`.
    ``progress(t, steps, note)`` is called on every rank after each check. Returns the
    settling time (s) from the model's time at the start."""
    t0 = model.time
    n = model.n_particles
    check = AtRest(model, ke_per_particle, check_every, n, progress)
    sim = Simulation(model, t0 + max_time,
                     max_steps=max(1, PARTICLE_STEPS_PER_CALL // max(1, n)))
    sim.add_callback("at_rest", check, StepInterval(max(1, round(check_every / model.dt))))
    sim.run()
    return model.time - t0
