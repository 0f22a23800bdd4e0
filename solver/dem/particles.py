"""Particle storage: the per-particle fields, their store, the box, the checkpoint state.

A structure of arrays with a capacity (:class:`ParticleStore`): rows ``0..n_own-1`` are
this rank's particles, ``n_own..n_own+n_ghost-1`` ghost copies of the neighbours'. Every
field of :data:`FIELDS` moves with a particle when it is re-sorted or migrates; rows are
packed into one flat float64 message (the int64 fields as their bits) by :func:`pack_rows`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from solver.dem.kernels import MAX_WALL_SLOTS

MAX_PARTNERS = 32   # tangential springs a particle can carry through a rebuild

# Per-particle fields: name -> (dtype, trailing shape). Every field moves with a particle
# when it is re-sorted or migrates; the step accumulators force/torque are zero then.
FIELDS: dict[str, tuple[type, tuple[int, ...]]] = {
    "pos": (np.float64, (3,)),
    "vel": (np.float64, (3,)),
    "vel_c": (np.float64, (3,)),
    "omega": (np.float64, (3,)),
    "omega_c": (np.float64, (3,)),
    "force_out": (np.float64, (3,)),
    "ext_force": (np.float64, (3,)),
    "ext_torque": (np.float64, (3,)),
    # the coupling's per-particle memory (solver.coupling.sides): the part of ext_force
    # the liquid gets back, its explicit added-mass part (N; the rest is drag and lift),
    # the interval's reaction so far (N), the velocity when the force was set, the last
    # cell in the liquid's grid
    "coupling_force": (np.float64, (3,)),
    "added_mass_force": (np.float64, (3,)),
    "coupling_reaction": (np.float64, (3,)),
    "vel_ref": (np.float64, (3,)),
    # the liquid's velocity fluctuation the grain sees (m/s; solver.coupling.dispersion)
    "turbulent_velocity": (np.float64, (3,)),
    # the grain's drag coefficient c = F_drag / u_r averaged over the interval (kg/s),
    # which the liquid takes implicitly with coupling.implicit_drag (solver.coupling.sides)
    "drag_coefficient": (np.float64, ()),
    # c (v − u′) over the interval (N): the drag's part the liquid takes explicitly
    "drag_momentum": (np.float64, (3,)),
    "radius": (np.float64, ()),
    "slot_n": (np.float64, (MAX_WALL_SLOTS, 3)),
    "slot_hist": (np.float64, (MAX_WALL_SLOTS, 3)),
    "partner_hist": (np.float64, (MAX_PARTNERS, 3)),
    "species": (np.int64, ()),
    "gid": (np.int64, ()),
    "partner_n": (np.int64, ()),
    "partner_gid": (np.int64, (MAX_PARTNERS,)),
    "fluid_cell": (np.int64, ()),
    # 1: the grain is fixed (bed.fixed_depth): the step leaves it in place and at rest
    "fixed": (np.int64, ()),
}
#: Fields a state saved before they existed restores with zeros: set anew before anything
#: reads them (the coupling sets added_mass_force at every force update and
#: drag_coefficient at every interval), or zero in every run that could have saved such a
#: state (turbulent_velocity: no dispersion then; fixed: no grain fixed then).
RESET_FIELDS = ("added_mass_force", "turbulent_velocity", "fixed", "drag_coefficient",
                "drag_momentum")
SCRATCH_FIELDS = {"force": (3,), "torque": (3,), "pos_ref": (3,)}
GHOST_FLOAT = ("pos", "vel_c", "omega_c", "radius")
GHOST_INT = ("species", "gid")


def default_skin(diameters) -> float:
    """Verlet skin (m) when none is given: a quarter of the smallest diameter."""
    return 0.25 * min(diameters)


def contact_range(diameters, skin: float | None = None) -> float:
    """Width (m) of the ghost layer on each slab face: largest diameter plus the skin.

    A slab must be at least twice this wide.
    """
    return max(diameters) + (default_skin(diameters) if skin is None else skin)


@dataclass
class DemState:
    """Everything a :class:`DemSystem` needs to continue a run (a checkpoint's content).

    ``fields`` holds every per-particle field of :data:`FIELDS`, one row per particle
    (rows in the ranks' owned order, rank by rank), with the tangential springs folded into
    the partner tables (``partner_n``, ``partner_gid``, ``partner_hist`` in m) and the wall
    springs in ``slot_n``/``slot_hist``. Neighbour lists and step scratch are not part of
    it: a rebuild makes them from these fields.
    """

    time: float                       # simulated time (s)
    step_count: int                   # time steps since the start
    fields: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_particles(self) -> int:
        return len(self.fields["gid"])


@dataclass(frozen=True)
class ParticleBox:
    """The box the particles live in: x from x0 over ``length`` (periodic or walled)."""

    x0: float
    length: float
    periodic: bool = True


class ParticleStore:
    """Structure of arrays with a capacity; owned rows first, ghost rows after."""

    def __init__(self, capacity: int = 64):
        self.capacity = 0
        self.arrays: dict[str, np.ndarray] = {}
        self.n_own = 0
        self.n_ghost = 0
        self.reserve(capacity)

    def reserve(self, capacity: int) -> None:
        if capacity <= self.capacity:
            return
        capacity = max(capacity, int(self.capacity * 1.5) + 16)
        specs = dict(FIELDS)
        specs.update({k: (np.float64, s) for k, s in SCRATCH_FIELDS.items()})
        for name, (dtype, shape) in specs.items():
            new = np.zeros((capacity, *shape), dtype=dtype)
            if name in self.arrays:
                new[: self.capacity] = self.arrays[name]
            self.arrays[name] = new
        self.capacity = capacity

    def __getattr__(self, name: str) -> np.ndarray:
        try:
            return self.__dict__["arrays"][name]
        except KeyError:
            raise AttributeError(name) from None

    def take_owned(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """Copies of every field's rows ``rows`` (an integer index array: numpy's
        indexing by it copies already)."""
        return {name: self.arrays[name][rows] for name in FIELDS}

    def set_owned(self, data: dict[str, np.ndarray]) -> None:
        n = len(data["gid"])
        self.reserve(n)
        for name in FIELDS:
            self.arrays[name][:n] = data[name]
        self.n_own = n
        self.n_ghost = 0
        for name in SCRATCH_FIELDS:
            self.arrays[name][:n] = 0.0


#: the columns each field takes in a packed row
WIDTH: dict[str, int] = {k: int(np.prod(shape)) if shape else 1
                         for k, (_, shape) in FIELDS.items()}


def pack_rows(data: dict[str, np.ndarray], float_names, int_names) -> np.ndarray:
    """The fields of ``data`` (rows of particles) side by side in one (n, width) float64
    array: the float64 fields ``float_names``, then the int64 fields ``int_names`` as their
    bits (viewed, not converted), so one message carries both exactly."""
    n = len(data["gid"])
    cols = [data[k].reshape(n, WIDTH[k]) for k in float_names]
    cols += [np.ascontiguousarray(data[k]).reshape(n, WIDTH[k]).view(np.float64)
             for k in int_names]
    return np.ascontiguousarray(np.concatenate(cols, axis=1))


def unpack_rows(rows: np.ndarray, float_names, int_names, out: dict[str, np.ndarray]) -> None:
    """The inverse of :func:`pack_rows`: columns of ``rows`` into ``out[name]`` (copies)."""
    n, c = len(rows), 0
    for k in (*float_names, *int_names):
        w = WIDTH[k]
        col = np.ascontiguousarray(rows[:, c:c + w])
        if FIELDS[k][0] is np.int64:
            col = col.view(np.int64)
        out[k] = col.reshape((n, *FIELDS[k][1]))
        c += w


FLOAT_FIELDS = [k for k, (t, _) in FIELDS.items() if t is np.float64]
INT_FIELDS = [k for k, (t, _) in FIELDS.items() if t is np.int64]
