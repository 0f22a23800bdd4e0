"""Validation cases of the DEM core, each against its analytic answer (MODEL.md §3).

Registered with solver.validation: restitution, incline, energy, momentum, packing,
decomposition. Tolerances are stated where each case is defined, with the reason.
"""

from __future__ import annotations

import math
import os
import tempfile

import numpy as np

from solver.dem.contact import ContactModel, Species, pair_tables
from solver.dem.system import DemSystem, Domain
from solver.dem.walls import box_walls, closed_box_walls
from solver.validation.registry import Measurement, validation_case

S_GRAIN = Species(0.002, 2000.0, "S")


# --------------------------------------------------------------------------- restitution
def _collision(e: float, pair: str, steps_per_contact: int, phase: float):
    """One normal impact: returns (rebound/impact speed ratio, contact time / t_c)."""
    contact = ContactModel(k_n=5000.0, restitution=e, friction=0.0)
    # t_c of the pair (the wall is the last species index), and Δt from it
    tc = float(pair_tables([S_GRAIN], contact).contact_time[0, 1 if pair == "particle-wall"
                                                              else 0])
    dt = tc / steps_per_contact
    v0 = 0.2
    r = 0.5 * S_GRAIN.diameter
    if pair == "particle-wall":
        walls = box_walls(0.02, 0.02, None, 0.005)
        system = DemSystem([S_GRAIN], contact, Domain(0.0, 0.02, True), walls=walls,
                           gravity=(0, 0, 0), dt=dt)
        # start a fraction `phase` of one step's travel before touching
        system.add_particles([[0.0101, 0.0103, r + (phase + 2.0) * v0 * dt]], [0],
                             vel=[[0, 0, -v0]])

        def gap(g):
            return g["pos"][0, 2] - r

        def speed(g):
            return g["vel"][0, 2]
    else:
        system = DemSystem([S_GRAIN], contact, Domain(0.0, 0.05, True), gravity=(0, 0, 0),
                           dt=dt)
        g0 = 0.5 * (phase + 2.0) * 2 * v0 * dt
        system.add_particles([[0.02 - r - g0, 0.0, 0.0], [0.02 + r + g0, 0.0, 0.0]], [0, 0],
                             vel=[[v0, 0, 0], [-v0, 0, 0]])
        v0 = 2 * v0

        def gap(g):
            return g["pos"][1, 0] - g["pos"][0, 0] - 2 * r

        def speed(g):
            return g["vel"][1, 0] - g["vel"][0, 0]
    times, gaps = [0.0], [gap(system.gather())]
    for _ in range(40 * steps_per_contact):
        system.run(1)
        g = system.gather()
        times.append(system.time)
        gaps.append(gap(g))
        if gaps[-2] < 0.0 <= gaps[-1]:
            break
    gaps = np.array(gaps)
    times = np.array(times)
    k_in = int(np.argmax(gaps < 0.0))
    k_out = len(gaps) - 1

    def crossing(k):
        # linear interpolation of the gap's zero between samples k-1 and k
        return times[k - 1] + (times[k] - times[k - 1]) * gaps[k - 1] / (gaps[k - 1] - gaps[k])

    duration = crossing(k_out) - crossing(k_in)
    system.run(2)   # the rebound speed once no contact force acts any more
    return speed(system.gather()) / v0, duration / tc


@validation_case("restitution", reduced={"phases": 3}, steps_per_contact=50, phases=5)
def restitution(steps_per_contact: int, phases: int) -> list[Measurement]:
    """Normal impacts rebound with the chosen e and last t_c (particle-particle and -wall).

    Tolerance: e within 1%, t_c within 2% (the issue's bounds). The explicit scheme's
    error comes from the dashpot force switching on and off mid-step; it is first order
    in Δt/t_c and depends on where in a step the impact falls, so every case is run at
    `phases` offsets and the worst is reported. At the default Δt = t_c/20 it reaches
    1.4% for e = 0.3 (docs/dem.md), so this check uses Δt = t_c/50 (0.2%).
    """
    out = []
    for pair in ("particle-particle", "particle-wall"):
        for e in (0.3, 0.6, 0.9):
            worst_e, worst_t = None, None
            for k in range(phases):
                ratio, tcr = _collision(e, pair, steps_per_contact, (k + 0.5) / phases)
                if worst_e is None or abs(ratio - e) > abs(worst_e - e):
                    worst_e = ratio
                if worst_t is None or abs(tcr - 1) > abs(worst_t - 1):
                    worst_t = tcr
            params = {"pair": pair, "e": e, "steps_per_contact": steps_per_contact}
            out.append(Measurement("restitution", worst_e, e, 0.01,
                                   {**params, "quantity": "rebound/impact speed"}))
            out.append(Measurement("restitution", worst_t, 1.0, 0.02,
                                   {**params, "quantity": "contact time / t_c"}))
    return out


# --------------------------------------------------------------------------- incline
def _incline_acceleration(theta_deg: float, mu: float, duration: float) -> float:
    theta = math.radians(theta_deg)
    g = 9.81
    contact = ContactModel(k_n=5000.0, restitution=0.5, friction=mu)
    # a flat floor of 3 mm quads along a periodic 30 mm strip: the ball crosses many faces
    walls = box_walls(0.03, 0.03, None, 0.003)
    system = DemSystem([S_GRAIN], contact, Domain(0.0, 0.03, True), walls=walls,
                       gravity=(g * math.sin(theta), 0.0, -g * math.cos(theta)))
    r = 0.5 * S_GRAIN.diameter
    rest = S_GRAIN.mass * g * math.cos(theta) / contact.k_n
    system.add_particles([[0.001, 0.015, r - rest]], [0])
    # let the tangential spring load (a few contact times), then fit x(t) = x0 + v0 t + a t²/2
    system.run(round(0.005 / system.dt))
    n_samples = 200
    every = max(1, round(duration / n_samples / system.dt))
    t, x, unwrapped, last = [], [], 0.0, None
    for _ in range(n_samples):
        system.run(every)
        xi = system.gather()["pos"][0, 0]
        if last is not None and xi < last - 0.015:
            unwrapped += 0.03      # crossed the periodic seam
        last = xi
        t.append(system.time)
        x.append(xi + unwrapped)
    coeff = np.polyfit(np.array(t) - t[0], np.array(x), 2)
    return 2.0 * coeff[0]


@validation_case("incline", reduced={"duration": 0.05}, duration=0.1, mu=0.5)
def incline(duration: float, mu: float) -> list[Measurement]:
    """A sphere on an incline rolls at (5/7) g sin θ below tan θ = 3.5 μ and slides above.

    Tolerance 1% (the issue's bound). Rolling: the linear tangential spring holds the
    contact point nearly at rest, so the mean acceleration is the rigid-body value;
    sliding: Coulomb friction μ F_n gives g (sin θ - μ cos θ) exactly.
    """
    g = 9.81
    out = []
    limit = math.degrees(math.atan(3.5 * mu))
    for theta in (0.4 * limit, limit + 0.5 * (90 - limit)):
        th = math.radians(theta)
        rolling = math.tan(th) < 3.5 * mu
        expected = 5.0 / 7.0 * g * math.sin(th) if rolling else g * (math.sin(th)
                                                                      - mu * math.cos(th))
        measured = _incline_acceleration(theta, mu, duration)
        out.append(Measurement("incline", measured, expected, 0.01,
                               {"theta_deg": round(theta, 3), "mu": mu,
                                "regime": "rolling" if rolling else "sliding"}))
    return out


# --------------------------------------------------------------------------- energy
@validation_case("energy", reduced={"steps": 20000}, particles=1000, steps=100000,
                 steps_per_contact=40)
def energy(particles: int, steps: int, steps_per_contact: int) -> list[Measurement]:
    """Without damping and friction, a particle gas in a closed box conserves energy.

    Tolerance 1e-4 relative over the run (the issue's bound). Leapfrog is symplectic and
    the kinetic energy is taken as its invariant m v_{n-1/2}·v_{n+1/2}/2, so what remains
    is the error each contact makes where the force switches on and off mid-step,
    O((ω Δt)²) per contact with random sign, so it wanders rather than drifts. Measured
    over 10⁵ steps: 1.1e-4 at Δt = t_c/20, 8.9e-5 at t_c/30, 1.0e-5 at t_c/40; the check
    runs at t_c/40 so that it tests conservation, not luck (docs/dem.md).
    """
    from solver.dem.insertion import box_bed

    rng = np.random.default_rng(7)
    side = 0.035
    contact = ContactModel(k_n=5000.0, restitution=1.0, friction=0.0)
    system = DemSystem([S_GRAIN], contact, Domain(0.0, side, periodic=False),
                       walls=closed_box_walls(side, side, side, side / 4),
                       gravity=(0, 0, 0), steps_per_contact=steps_per_contact)
    pos, idx = box_bed([S_GRAIN], [particles], side, side, side, rng, periodic_x=False)
    vel = rng.normal(0.0, 0.1, (particles, 3))
    system.add_particles(pos, idx, vel=vel)
    system.run(1)
    e0 = system.energy()["total"]
    worst = 0.0
    chunk = max(1, steps // 50)
    for _ in range(steps // chunk):
        system.run(chunk)
        worst = max(worst, abs(system.energy()["total"] - e0) / e0)
    return [Measurement("energy", worst, 0.0, 1e-4,
                        {"particles": particles, "steps": steps,
                         "quantity": "max |E - E0| / E0"}, absolute=True)]


# --------------------------------------------------------------------------- momentum
@validation_case("momentum", reduced={"steps": 5000}, particles=500, steps=20000)
def momentum(particles: int, steps: int) -> list[Measurement]:
    """With gravity and walls off, total linear momentum is conserved to round-off.

    Contacts are damped and frictional (the general case). Tolerance 1e-12 of the total
    momentum scale Σ m |v|: each pair force is applied equal and opposite, and across the
    periodic seam each side computes the same pair, so only round-off remains.
    """
    from solver.dem.insertion import box_bed

    rng = np.random.default_rng(3)
    side = 0.03
    contact = ContactModel(k_n=5000.0, restitution=0.5, friction=0.5)
    system = DemSystem([S_GRAIN], contact, Domain(0.0, side, periodic=True), gravity=(0, 0, 0))
    pos, idx = box_bed([S_GRAIN], [particles], side, side, side, rng)
    vel = rng.normal(0.0, 0.1, (particles, 3))
    vel[:, 0] += 0.05
    system.add_particles(pos, idx, vel=vel)
    m = S_GRAIN.mass
    p0 = system.momentum().copy()
    scale = m * np.sum(np.linalg.norm(vel, axis=1))
    system.run(steps)
    drift = float(np.linalg.norm(system.momentum() - p0) / scale)
    return [Measurement("momentum", drift, 0.0, 1e-12,
                        {"particles": particles, "steps": steps,
                         "quantity": "|P - P0| / sum m|v|"}, absolute=True)]


# --------------------------------------------------------------------------- packing
def solid_fraction(pos: np.ndarray, radius: np.ndarray, lo, hi, spacing: float) -> float:
    """Volume fraction of spheres in the box [lo, hi], by counting lattice points inside."""
    from solver.dem.kernels import bin_particles, count_points_in_spheres

    axes = [np.arange(lo[a] + 0.5 * spacing, hi[a], spacing) for a in range(3)]
    h = 2.0 * radius.max()
    origin = np.asarray(lo, dtype=np.float64) - h
    dims = np.ceil((np.asarray(hi) - origin + h) / h).astype(np.int64)
    start, items = bin_particles(np.ascontiguousarray(pos), len(pos), origin, 1.0 / h, dims)
    inside = count_points_in_spheres(axes[0], axes[1], axes[2], np.ascontiguousarray(pos),
                                     radius, start, items, origin, 1.0 / h, dims)
    return inside / (len(axes[0]) * len(axes[1]) * len(axes[2]))


@validation_case("packing", reduced={"particles": 1500}, particles=3000)
def packing(particles: int) -> list[Measurement]:
    """A settled random bed of equal frictional spheres has a solid fraction 0.57-0.64.

    The range is the issue's (random loose to random close packing). Measured in the bed's
    interior, two diameters away from the side walls, floor and surface, where wall
    ordering does not bias it.
    """
    from solver.dem.insertion import box_bed, settle

    rng = np.random.default_rng(11)
    d = S_GRAIN.diameter
    lx, ly = 0.03, 0.03
    # k_n = 1000 N/m keeps overlaps below 1e-3 d under the bed's weight (the packing does
    # not depend on the stiffness then) and settles √5 times faster than 5000 N/m
    contact = ContactModel(k_n=1000.0, restitution=0.3, friction=0.5)
    system = DemSystem([S_GRAIN], contact, Domain(0.0, lx, True),
                       walls=box_walls(lx, ly, None, 0.005))
    # insert loosely (solid fraction 0.15) so that random placement always succeeds
    height = particles * math.pi / 6 * d**3 / (lx * ly * 0.15)
    pos, idx = box_bed([S_GRAIN], [particles], lx, ly, height, rng)
    system.add_particles(pos, idx)
    settle(system, max_time=1.0)
    g = system.gather()
    top = np.percentile(g["pos"][:, 2] + g["radius"], 98)
    lo = (0.0, 2 * d, 2 * d)
    hi = (lx, ly - 2 * d, top - 2 * d)
    # periodic x: add the images of particles near the seam, which fill the region's ends
    near = np.abs(g["pos"][:, 0] - 0.5 * lx) > 0.5 * lx - d
    shift = np.where(g["pos"][near, 0] < 0.5 * lx, lx, -lx)
    images = g["pos"][near].copy()
    images[:, 0] += shift
    phi = solid_fraction(np.concatenate([g["pos"], images]),
                         np.concatenate([g["radius"], g["radius"][near]]), lo, hi, d / 10)
    return [Measurement("packing", phi, 0.605, 0.035 / 0.605,
                        {"particles": particles, "range": [0.57, 0.64],
                         "bed_height_m": float(top)},
                        passed_override=bool(0.57 <= phi <= 0.64))]


# --------------------------------------------------------------------------- decomposition
@validation_case("decomposition", reduced={"crossing_steps": 4000}, steps=500,
                 crossing_steps=10000, ranks=[1, 2, 4])
def decomposition(steps: int, crossing_steps: int, ranks: list[int]) -> list[Measurement]:
    """1, 2 and 4 ranks give the same particle states; migration loses nothing.

    Tolerance 1e-9 relative (the issue's bound): only the order of force sums and which
    side of a pair computes it differ between decompositions, i.e. round-off.
    """
    from solver.parallel.launch import run_mpi

    out = []
    with tempfile.TemporaryDirectory() as tmp:
        states = {}
        for n in ranks:
            f = os.path.join(tmp, f"eq{n}.npz")
            run_mpi(["solver.dem.mpi_check", "equality", "--steps", str(steps), "--out", f],
                    n, timeout=900)
            states[n] = dict(np.load(f))
        ref = states[ranks[0]]
        scale = {k: np.max(np.abs(ref[k])) for k in ("pos", "vel", "omega")}
        for n in ranks[1:]:
            err = max(float(np.max(np.abs(states[n][k] - ref[k])) / scale[k])
                      for k in ("pos", "vel", "omega"))
            same_ids = bool(np.array_equal(states[n]["gid"], ref["gid"]))
            out.append(Measurement("decomposition", err, 0.0, 1e-9,
                                   {"ranks": n, "versus": ranks[0], "steps": steps,
                                    "quantity": "max relative state difference"},
                                   absolute=True, passed_override=same_ids and err <= 1e-9))
        n = max(ranks)
        f = os.path.join(tmp, "cross.npz")
        run_mpi(["solver.dem.mpi_check", "crossing", "--steps", str(crossing_steps), "--out",
                 f], n, timeout=900)
        res = np.load(f)
        out.append(Measurement("decomposition", float(res["worst_count_error"]), 0.0, 0.0,
                               {"ranks": n, "steps": crossing_steps,
                                "seam_crossings": int(res["seam_crossings"]),
                                "face_crossings": int(res["face_crossings"]),
                                "quantity": "particles lost or duplicated"}, absolute=True))
    return out

