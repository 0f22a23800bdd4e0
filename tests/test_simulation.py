"""The time loop (solver.simulation): schedules, stop conditions, checkpoint and resume.

The model here is the smallest real one: dy/dt = -y by forward Euler, whose state is
(time, step, y), so a resumed loop can be compared bit for bit with an uninterrupted one.
"""

from __future__ import annotations

import math

import pytest

from solver.simulation import Simulation, StepInterval, TimeInterval


class Decay:
    def __init__(self, dt: float = 1e-3):
        self.dt, self.time, self.step_count, self.y = dt, 0.0, 0, 1.0
        self.calls: list[int] = []

    def advance(self, n: int) -> None:
        self.calls.append(n)
        for _ in range(n):
            self.y -= self.dt * self.y
            self.step_count += 1
            self.time = self.step_count * self.dt


def test_time_schedule_hits_every_multiple_and_the_stop_time():
    m = Decay(dt=1e-3)
    sim = Simulation(m, stop_time=0.1)
    seen = []
    sim.add_callback("snap", lambda s: seen.append(s.model.step_count), TimeInterval(0.0125))
    assert sim.run() == "stop_time"
    # 0.0125 s is 12.5 steps: each event falls on the step nearest its multiple
    assert len(seen) == 8 and m.step_count == 100
    assert all(abs(s * 1e-3 - 0.0125 * k) <= 0.5e-3 + 1e-12 for k, s in enumerate(seen, 1))
    assert sum(m.calls) == 100 and len(m.calls) <= 9        # one advance per event


def test_step_schedule_and_order_of_events():
    m = Decay()
    sim = Simulation(m, stop_time=0.05)
    log = []
    sim.add_callback("a", lambda s: log.append(("a", s.model.step_count)), StepInterval(20))
    sim.add_callback("b", lambda s: log.append(("b", s.model.step_count)), StepInterval(10))
    sim.add_checkpoint("ck", lambda s: log.append(("ck", s.model.step_count)),
                       StepInterval(20))
    sim.run()
    assert log == [("b", 10), ("a", 20), ("b", 20), ("ck", 20), ("b", 30), ("a", 40),
                   ("b", 40), ("ck", 40), ("b", 50)]      # no checkpoint at the stop time


def test_a_callback_stops_the_run_and_no_checkpoint_follows():
    m = Decay()
    sim = Simulation(m, stop_time=10.0)
    checkpoints = []

    def at_rest(s):
        if s.model.y < 0.5:
            s.stop("at_rest")

    sim.add_callback("rest", at_rest, TimeInterval(0.01))
    sim.add_checkpoint("ck", lambda s: checkpoints.append(s.model.time), TimeInterval(0.01))
    assert sim.run() == "at_rest"
    assert m.y < 0.5 and m.time == pytest.approx(0.7, abs=0.011)   # e^-t = 1/2 at t = ln 2
    assert checkpoints and checkpoints[-1] < m.time - 0.005


def _loop(model, events, stop_time=0.2):
    sim = Simulation(model, stop_time)
    sim.add_callback("snap", lambda s: events.append((s.model.step_count, s.model.y)),
                     TimeInterval(0.015))
    return sim


def test_resumed_loop_equals_the_uninterrupted_one():
    straight: list = []
    _loop(Decay(), straight).run()

    class Killed(Exception):
        pass

    saved = {}
    first: list = []
    sim = _loop(Decay(), first)

    def checkpoint(s):
        saved.update(step=s.model.step_count, time=s.model.time, y=s.model.y,
                     loop=s.loop_state())
        if s.model.step_count >= 90:     # killed right after the checkpoint at 0.12 s
            raise Killed

    sim.add_checkpoint("ck", checkpoint, TimeInterval(0.04))
    with pytest.raises(Killed):
        sim.run()
    model = Decay()
    model.step_count, model.time, model.y = saved["step"], saved["time"], saved["y"]
    rest: list = []
    again = _loop(model, rest)
    again.add_checkpoint("ck", lambda s: None, TimeInterval(0.04))
    again.restore_loop(saved["loop"])
    again.run()
    assert saved["step"] == 120 and len(first) == 8
    assert first + rest == straight          # bit for bit, no event lost or repeated
    with pytest.raises(ValueError, match="unknown"):
        again.restore_loop({"nope": 1.0})


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan])
def test_bad_intervals_and_stop_times_are_refused(bad):
    with pytest.raises(ValueError, match="interval"):
        TimeInterval(bad)
    with pytest.raises(ValueError, match="stop_time"):
        Simulation(Decay(), bad)
    with pytest.raises(ValueError, match="step"):
        StepInterval(0)
