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


@dataclass
class Callback:
    """``func(simulation)`` called whenever ``schedule`` is due."""

    func: Callable[[Simulation], None]
    schedule: Schedule


class Simulation:
    """Advance ``model`` until ``stop_time`` (s) or until a callback calls :meth:`stop`.

    Parameters
    ----------
    model : anything with ``time``, ``step_count``, ``dt`` and ``advance(n)``.
    stop_time : model time (s) at which the run ends.
    """

    def __init__(self, model: Model, stop_time: float):
        if not stop_time > 0.0 or not math.isfinite(stop_time):
            raise ValueError(f"stop_time must be a finite time > 0 s, got {stop_time}")
        self.model = model
        self.stop_time = float(stop_time)
        self.callbacks: dict[str, Callback] = {}
        self.checkpoints: dict[str, Callback] = {}
        self.stop_reason: str | None = None

    def add_callback(self, name: str, func: Callable[[Simulation], None],
                     schedule: Schedule) -> None:
        """Call ``func(self)`` on ``schedule`` (in the order added)."""
        self.callbacks[name] = Callback(func, schedule)

    def add_checkpoint(self, name: str, func: Callable[[Simulation], None],
                       schedule: Schedule) -> None:
        """Call ``func(self)`` on ``schedule``, after the callbacks, only if the run goes on."""
        self.checkpoints[name] = Callback(func, schedule)

    def stop(self, reason: str) -> None:
        """End the run after the current event (called from a callback)."""
        self.stop_reason = reason

    @property
    def time_left(self) -> float:
        return self.stop_time - self.model.time

    def _stop_time_reached(self) -> bool:
        return self.model.time >= self.stop_time - 0.5 * self.model.dt

    def run(self) -> str:
        """Run to the end; returns why it ended ("stop_time" or a callback's reason)."""
        model = self.model
        everything = [*self.callbacks.values(), *self.checkpoints.values()]
        self.stop_reason = "stop_time" if self._stop_time_reached() else None
        while self.stop_reason is None:
            n = max(1, round(self.time_left / model.dt))
            for cb in everything:
                n = min(n, cb.schedule.steps_to_next(model))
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
        return self.stop_reason

    def loop_state(self) -> dict[str, Any]:
        """What the schedules remember (the next due time or step of each), by name."""
        return {name: cb.schedule.next
                for name, cb in (*self.callbacks.items(), *self.checkpoints.items())}

    def restore_loop(self, state: dict[str, Any]) -> None:
        """Set the schedules from :meth:`loop_state` of a checkpointed run."""
        named = {**self.callbacks, **self.checkpoints}
        unknown = set(state) - set(named)
        if unknown:
            raise ValueError(f"loop state names unknown callbacks: {sorted(unknown)}")
        for name, value in state.items():
            named[name].schedule.next = value
