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


class _Out:
    """A do-nothing output that logs its writes."""

    def __init__(self, log: list, schedule) -> None:
        self.log, self.schedule = log, schedule

    def write(self, sim) -> None:
        self.log.append(("out", sim.model.step_count))

    def state(self) -> dict:
        return {}

    def restore(self, state: dict) -> None:
        pass

    def close(self, complete: bool) -> None:
        pass


def test_checkpoint_at_end_is_the_checkpoint_a_longer_run_takes_there():
    """With checkpoint_at_end the stop time also gets the checkpoints, before the final
    outputs (which a longer run would not write there) and with the schedules past it:
    resumed to a later stop, the loop meets the events of the longer run, step for step."""
    def events(stop_time: float, at_end: bool, resume_from: dict | None = None):
        m, log, saved = Decay(), [], {}
        if resume_from is not None:
            m.time, m.step_count, m.y = resume_from["model"]
        sim = Simulation(m, stop_time)
        sim.checkpoint_at_end = at_end
        sim.add_output("out", _Out(log, TimeInterval(0.015)))

        def ck(s):
            log.append(("ck", s.model.step_count))
            saved.update(loop=s.loop_state(), model=(m.time, m.step_count, m.y))

        sim.add_checkpoint("ck", ck, TimeInterval(0.01))
        if resume_from is not None:
            sim.restore_loop(resume_from["loop"])
        sim.run()
        return log, saved, m.y

    longer, _, y_longer = events(0.06, False)
    short, saved, _ = events(0.04, True)
    # the end (step 40) gets its checkpoint, then the final output (the last was at 30)
    assert short[-2:] == [("ck", 40), ("out", 40)] and saved["loop"]["ck"] > 0.04
    assert events(0.04, False)[0][-1] == ("out", 40)             # without: no checkpoint
    assert ("ck", 40) not in events(0.04, False)[0]
    rest, _, y_rest = events(0.06, True, saved)
    assert short[:-1] + rest == longer + [("ck", 60)]          # + the new end's checkpoint
    assert y_rest == y_longer                                 # bit for bit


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


class Recorder:
    """An Output that keeps what it wrote in memory: (step, y) per write."""

    def __init__(self, interval: float):
        self.schedule = TimeInterval(interval)
        self.written: list[tuple[int, float]] = []
        self.closed: bool | None = None

    def write(self, sim):
        self.written.append((sim.model.step_count, sim.model.y))

    def state(self):
        return {"count": len(self.written)}

    def restore(self, state):
        self.restored = state["count"]

    def close(self, complete):
        self.closed = complete


def test_outputs_get_their_initial_and_final_writes():
    m = Decay()
    sim = Simulation(m, stop_time=0.1)
    out = Recorder(0.03)
    sim.add_output("rec", out)
    assert sim.run() == "stop_time"
    steps = [s for s, _ in out.written]
    # t = 0, every 30 steps, and the end (100 is not a multiple of 30)
    assert steps == [0, 30, 60, 90, 100]
    sim.close(True)
    assert out.closed is True


def test_no_second_final_write_when_the_end_falls_on_the_schedule():
    m = Decay()
    sim = Simulation(m, stop_time=0.09)
    out = Recorder(0.03)
    sim.add_output("rec", out)
    sim.run()
    assert [s for s, _ in out.written] == [0, 30, 60, 90]


def test_an_interrupted_run_writes_no_final_output():
    m = Decay()
    sim = Simulation(m, stop_time=1.0)
    out = Recorder(0.03)
    sim.add_output("rec", out)
    sim.add_callback("stop", lambda s: s.stop("interrupted", final_outputs=False)
                     if s.model.step_count >= 40 else None, StepInterval(10))
    assert sim.run() == "interrupted"
    assert [s for s, _ in out.written] == [0, 30]


def test_resumed_outputs_continue_where_the_checkpoint_left_them():
    straight = Recorder(0.015)
    sim = Simulation(Decay(), 0.2)
    sim.add_output("rec", straight)
    sim.run()

    class Killed(Exception):
        pass

    saved = {}
    first = Recorder(0.015)
    sim = Simulation(Decay(), 0.2)
    sim.add_output("rec", first)

    def checkpoint(s):
        saved.update(step=s.model.step_count, time=s.model.time, y=s.model.y,
                     loop=s.loop_state())
        if s.model.step_count >= 90:
            raise Killed

    sim.add_checkpoint("ck", checkpoint, TimeInterval(0.04))
    with pytest.raises(Killed):
        sim.run()
    model = Decay()
    model.step_count, model.time, model.y = saved["step"], saved["time"], saved["y"]
    rest = Recorder(0.015)
    again = Simulation(model, 0.2)
    again.add_output("rec", rest)
    again.add_checkpoint("ck", lambda s: None, TimeInterval(0.04))
    again.restore_loop(saved["loop"])
    assert again.resumed and rest.restored == len(first.written)
    again.run()
    assert first.written + rest.written == straight.written   # no initial write again


def test_max_steps_bounds_every_advance_call():
    m = Decay()
    sim = Simulation(m, stop_time=0.1, max_steps=7)
    sim.add_callback("snap", lambda s: None, TimeInterval(0.05))
    sim.run()
    assert max(m.calls) == 7 and sum(m.calls) == 100
    with pytest.raises(ValueError, match="max_steps"):
        Simulation(Decay(), 1.0, max_steps=0)


def test_settle_stops_at_rest():
    from solver.simulation import settle

    class Cooling(Decay):
        n_particles = 4

        def kinetic_energy(self):
            return 4 * self.y        # per particle: y

    m = Cooling(dt=1e-3)
    notes = []
    t = settle(m, ke_per_particle=0.5, max_time=5.0, check_every=0.01,
               progress=lambda time, steps, note: notes.append(note))
    # y = e^-t falls below 1/2 at ln 2 = 0.693 s; checks every 10 steps
    assert 0.69 <= t <= 0.71 and m.y < 0.5
    assert notes and "at rest < 5.0e-01" in notes[-1]
    m2 = Cooling()
    assert settle(m2, ke_per_particle=1e-9, max_time=0.05) == pytest.approx(0.05)
