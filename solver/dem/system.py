"""DemSystem: particle state, neighbour lists, ghosts and the time loop of one rank.

Data flow per step: ghost state in (copy or MPI) -> fused contact + integration kernel ->
displacement check; when some particle has moved more than half the skin anywhere, every
rank rebuilds together: histories to per-particle tables, periodic wrap, migration, sort by
cell, ghost selection, Verlet and wall lists.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from solver.dem import kernels as K
from solver.dem.contact import ContactModel, PairTables, Species, default_time_step, pair_tables
from solver.dem.walls import WallMesh, WallTriangles, no_walls, prepare_triangles
from solver.parallel.slab import SlabTopology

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
    "radius": (np.float64, ()),
    "slot_n": (np.float64, (K.MAX_WALL_SLOTS, 3)),
    "slot_hist": (np.float64, (K.MAX_WALL_SLOTS, 3)),
    "partner_hist": (np.float64, (MAX_PARTNERS, 3)),
    "species": (np.int64, ()),
    "gid": (np.int64, ()),
    "partner_n": (np.int64, ()),
    "partner_gid": (np.int64, (MAX_PARTNERS,)),
}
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
class Domain:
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
        return {name: self.arrays[name][rows].copy() for name in FIELDS}

    def set_owned(self, data: dict[str, np.ndarray]) -> None:
        n = len(data["gid"])
        self.reserve(n)
        for name in FIELDS:
            self.arrays[name][:n] = data[name]
        self.n_own = n
        self.n_ghost = 0
        for name in SCRATCH_FIELDS:
            self.arrays[name][:n] = 0.0


def _pack(data: dict[str, np.ndarray], names, dtype) -> np.ndarray:
    n = len(data["gid"])
    cols = []
    for k in names:
        shape = FIELDS[k][1]
        width = int(np.prod(shape)) if shape else 1
        cols.append(data[k].reshape(n, width).astype(dtype, copy=False))
    return np.ascontiguousarray(np.concatenate(cols, axis=1))


def _unpack(rows: np.ndarray, names, out: dict[str, np.ndarray]) -> None:
    c = 0
    for k in names:
        dtype, shape = FIELDS[k]
        w = int(np.prod(shape)) if shape else 1
        out[k] = rows[:, c:c + w].reshape((len(rows), *shape)).astype(dtype)
        c += w


_FLOAT_FIELDS = [k for k, (t, _) in FIELDS.items() if t is np.float64]
_INT_FIELDS = [k for k, (t, _) in FIELDS.items() if t is np.int64]


class DemSystem:
    """The DEM state of one rank and its time loop.

    Parameters
    ----------
    species : particle species (diameter m, density kg/m³)
    contact : contact law parameters
    domain : extent along x (the decomposed, usually periodic, axis)
    walls : wall surface, or None
    gravity : (3,) m/s²
    dt : time step (s); default t_c / steps_per_contact of the stiffest pair
    steps_per_contact : steps per shortest contact duration when dt is not given (20)
    skin : Verlet skin (m); default 0.25 of the smallest diameter
    comm : mpi4py communicator for a slab decomposition along x, or None
    """

    def __init__(self, species: list[Species], contact: ContactModel, domain: Domain,
                 walls: WallMesh | None = None, gravity=(0.0, 0.0, -9.81),
                 dt: float | None = None, skin: float | None = None, comm=None,
                 steps_per_contact: int = 20):
        if not species:
            raise ValueError("at least one particle species is needed")
        self.species = list(species)
        self.contact = contact
        self.domain = domain
        self.tables: PairTables = pair_tables(self.species, contact)
        self._dt = (float(dt) if dt is not None
                    else default_time_step(self.tables, 1.0 / steps_per_contact))
        if not self._dt > 0.0:
            raise ValueError(f"time step must be > 0, got {self._dt}")
        diameters = [s.diameter for s in self.species]
        dmax = max(diameters)
        self.skin = float(skin) if skin is not None else default_skin(diameters)
        self.gravity = np.asarray(gravity, dtype=np.float64)
        self.topo = SlabTopology(domain.x0, domain.length, domain.periodic, comm)
        self.ghost_cut = contact_range(diameters, self.skin)
        if self.topo.width < 2.0 * self.ghost_cut and (self.topo.parallel or domain.periodic):
            raise ValueError(
                f"slab width {self.topo.width:.4g} m is less than twice the contact range "
                f"{self.ghost_cut:.4g} m: use fewer ranks or a longer domain")
        self.cell = dmax + self.skin
        reach = 0.5 * dmax + self.skin
        self.walls: WallTriangles = (
            prepare_triangles(walls, x0=domain.x0,
                              length=domain.length if domain.periodic else None, reach=reach)
            if walls is not None else no_walls())
        self.mass_s = np.array([s.mass for s in self.species])
        self.inv_mass_s = 1.0 / self.mass_s
        self.inv_inertia_s = np.array([1.0 / s.inertia for s in self.species])
        self.p = ParticleStore()
        self.time = 0.0
        self.step_count = 0
        self.rebuilds = 0
        # Particles this rank moved at rebuilds (diagnostics): wrapped across the periodic
        # seam, and handed to a neighbour slab across a slab face other than the seam.
        self.crossings = {"seam": 0, "slab_face": 0}
        self.energy_local = np.zeros(4)
        self.timers = {"contacts": 0.0, "exchange": 0.0, "rebuild": 0.0}
        self._scratch_f = np.zeros((K.MAX_WALL_CANDIDATES, 7))
        self._scratch_i = np.zeros((K.MAX_WALL_CANDIDATES, 2), dtype=np.int64)
        self.nbr_start = np.zeros(1, dtype=np.int64)
        self.nbr_j = np.zeros(0, dtype=np.int64)
        self.nbr_hist = np.zeros((0, 3))
        self.wall_start = np.zeros(1, dtype=np.int64)
        self.wall_tri = np.zeros(0, dtype=np.int64)
        self._built = False
        # True after restore()/state(): the next rebuild keeps the partner tables as they
        # are (they hold the springs) instead of refolding lists that no longer match.
        self._keep_partners = False

    @property
    def dt(self) -> float:
        """Time step (s)."""
        return self._dt

    @dt.setter
    def dt(self, value: float) -> None:
        if not value > 0.0:
            raise ValueError(f"time step must be > 0, got {value}")
        self._dt = float(value)
        if self._built:
            self._args = self._kernel_args()

    # ------------------------------------------------------------------ set-up
    def add_particles(self, pos, species, vel=None, omega=None, gid=None) -> None:
        """Add particles given on every rank (the global set); each rank keeps its slab's."""
        pos = np.ascontiguousarray(pos, dtype=np.float64).reshape(-1, 3)
        n = len(pos)
        species = np.asarray(species, dtype=np.int64).reshape(n)
        if n and (species.min() < 0 or species.max() >= len(self.species)):
            raise ValueError("particle species index out of range")
        if not np.all(np.isfinite(pos)):
            raise ValueError("particle positions must be finite")
        gid = np.arange(n, dtype=np.int64) if gid is None else np.asarray(gid, np.int64)
        data = {k: np.zeros((n, *shape), dtype=t) for k, (t, shape) in FIELDS.items()}
        data["pos"] = pos.copy()
        data["species"] = species
        data["gid"] = gid
        data["radius"] = np.array([0.5 * s.diameter for s in self.species])[species]
        if vel is not None:
            data["vel"] = np.asarray(vel, dtype=np.float64).reshape(n, 3).copy()
            data["vel_c"] = data["vel"].copy()
        if omega is not None:
            data["omega"] = np.asarray(omega, dtype=np.float64).reshape(n, 3).copy()
            data["omega_c"] = data["omega"].copy()
        if self.domain.periodic:
            data["pos"][:, 0] = self.domain.x0 + np.mod(data["pos"][:, 0] - self.domain.x0,
                                                         self.domain.length)
        mine = self.topo.slab_of(data["pos"][:, 0]) == self.topo.rank
        current = self.p.take_owned(np.arange(self.p.n_own))
        merged = {k: np.concatenate([current[k], data[k][mine]]) for k in FIELDS}
        self.p.set_owned(merged)
        self._built = False

    # ------------------------------------------------------------------ checkpoints
    def state(self) -> DemState:
        """This rank's owned particles and the clock, as a :class:`DemState` (copies).

        The springs of the current neighbour list are folded into the partner tables, and
        the next step rebuilds the lists from exactly those tables, as a system restored
        from this state does. Why: a rebuild re-sorts the particles and re-orders the
        contact sums, so only a run that rebuilds at the same step as the restored one
        continues bit for bit like it (on one rank; with more, rows can arrive in another
        order). The extra rebuild per checkpoint costs about one step's worth of work.
        Collective in the sense that every rank must call it at the same step.
        """
        if self._built:
            self._fold_histories()
            self._built = False
            self._keep_partners = True
        n = self.p.n_own
        return DemState(self.time, self.step_count, self.p.take_owned(np.arange(n)))

    def gather_state(self) -> DemState | None:
        """:meth:`state` of every rank, concatenated rank by rank on rank 0 (collective).

        Returns None on the other ranks.
        """
        mine = self.state()
        if not self.topo.parallel:
            return mine
        parts = self.topo.comm.gather(mine.fields, root=0)
        if parts is None:
            return None
        return DemState(mine.time, mine.step_count,
                        {k: np.concatenate([d[k] for d in parts]) for k in FIELDS})

    def restore(self, state: DemState) -> None:
        """Replace the particles and the clock by a (global) :class:`DemState`.

        Every rank is given the whole state and keeps the particles of its slab, in the
        state's row order; the rank count may differ from the one that saved it (particles
        are redistributed by slab, with their gid and every field). The next step rebuilds
        the lists keeping the partner tables, so the tangential springs carry over.
        """
        missing = sorted(set(FIELDS) - set(state.fields))
        if missing:
            raise ValueError(f"the state lacks the per-particle field(s) {missing}")
        n = state.n_particles
        data = {}
        for name, (dtype, shape) in FIELDS.items():
            a = np.asarray(state.fields[name])
            if a.shape != (n, *shape):
                raise ValueError(f"state field {name!r} has shape {a.shape}, "
                                 f"expected {(n, *shape)}")
            data[name] = a.astype(dtype, copy=False)
        if n and (data["species"].min() < 0 or data["species"].max() >= len(self.species)):
            raise ValueError("particle species index out of range")
        # slab_of clips x outside the domain to the end slabs; the rebuild then wraps and
        # migrates those particles as it does after any step.
        mine = np.nonzero(self.topo.slab_of(data["pos"][:, 0]) == self.topo.rank)[0]
        self.p.set_owned({k: v[mine] for k, v in data.items()})
        self.time = float(state.time)
        self.step_count = int(state.step_count)
        self._built = False
        self._keep_partners = True

    # ------------------------------------------------------------------ rebuild
    def _wrap_and_migrate(self) -> None:
        p, topo = self.p, self.topo
        n = p.n_own
        wrapped = np.zeros(n, dtype=bool)
        if self.domain.periodic:
            x = p.pos[:n, 0]
            inside = self.domain.x0 + np.mod(x - self.domain.x0, self.domain.length)
            wrapped = np.abs(inside - x) > 0.5 * self.domain.length
            x[:] = inside
            self.crossings["seam"] += int(np.count_nonzero(wrapped))
        if not topo.parallel:
            return
        dest = topo.slab_of(p.pos[:n, 0])
        stay = dest == topo.rank
        self.crossings["slab_face"] += int(np.count_nonzero(~stay & ~wrapped))
        if np.all(stay):
            out_l = out_r = np.zeros(0, dtype=np.int64)
        else:
            go_left = (~stay) & (dest == (topo.left if topo.left is not None else -1))
            go_right = (~stay) & ~go_left
            out_l, out_r = np.nonzero(go_left)[0], np.nonzero(go_right)[0]
        parts = []
        rows = {}
        for tag, idx in (("l", out_l), ("r", out_r)):
            d = p.take_owned(idx)
            rows[tag] = (_pack(d, _FLOAT_FIELDS, np.float64), _pack(d, _INT_FIELDS, np.int64))
        fl, fr = topo.exchange(rows["l"][0], rows["r"][0])
        il, ir = topo.exchange(rows["l"][1], rows["r"][1])
        keep = p.take_owned(np.nonzero(stay)[0])
        parts.append(keep)
        for frows, irows in ((fl, il), (fr, ir)):
            d: dict[str, np.ndarray] = {}
            _unpack(frows, _FLOAT_FIELDS, d)
            _unpack(irows, _INT_FIELDS, d)
            parts.append(d)
        p.set_owned({k: np.concatenate([d[k] for d in parts]) for k in FIELDS})

    def _grid(self):
        p = self.p
        n_tot = p.n_own + p.n_ghost
        pts = p.pos[:n_tot]
        lo = pts.min(axis=0) - self.cell if n_tot else np.zeros(3)
        hi = pts.max(axis=0) + self.cell if n_tot else np.ones(3)
        if self.walls.count:
            wlo = self.walls.points.reshape(-1, 3).min(axis=0)
            whi = self.walls.points.reshape(-1, 3).max(axis=0)
            lo = np.maximum(lo, wlo - self.cell)
            hi = np.minimum(hi, whi + self.cell)
        dims = np.maximum(1, np.minimum(np.ceil((hi - lo) / self.cell), 1024)).astype(np.int64)
        # Cells never smaller than the contact range, so 27 cells hold every partner.
        h = max(self.cell, float(np.max((hi - lo) / dims)))
        return np.ascontiguousarray(lo), 1.0 / h, dims

    def rebuild(self) -> None:
        """Re-sort, migrate and re-list (collective over the ranks)."""
        p = self.p
        if self._built:
            self._fold_histories()
        elif not self._keep_partners:   # new particles: no springs yet
            p.partner_n[: p.n_own] = 0
        self._keep_partners = False
        self._wrap_and_migrate()
        p.n_ghost = 0
        origin, inv_h, dims = self._grid()
        order = K.sort_order_by_cell(p.pos, p.n_own, origin, inv_h, dims)
        p.set_owned(p.take_owned(order))
        self._select_ghosts()
        origin, inv_h, dims = self._grid()
        n_tot = p.n_own + p.n_ghost
        self.nbr_start, self.nbr_j, self.nbr_hist = K.build_neighbour_list(
            p.n_own, n_tot, p.pos, p.radius, p.gid, self.skin, origin, inv_h, dims,
            p.partner_n, p.partner_gid, p.partner_hist)
        self.wall_start, self.wall_tri = K.build_wall_list(
            p.n_own, p.pos, p.radius, self.skin, self.walls.points, origin, inv_h, dims)
        # A particle with no wall face within reach cannot touch one before the next
        # rebuild: its wall springs end here (the step only visits particles near walls).
        far = np.nonzero(np.diff(self.wall_start) == 0)[0]
        p.slot_n[far] = 0.0
        p.pos_ref[: p.n_own] = p.pos[: p.n_own]
        self._built = True
        self._args = self._kernel_args()   # arrays and counts are fixed until the next rebuild
        self._disp2 = 0.0
        self.rebuilds += 1

    def _fold_histories(self) -> None:
        """Copy the springs of the neighbour list into the owned partner tables."""
        p = self.p
        need = K.histories_to_partners(p.n_own, p.gid, self.nbr_start, self.nbr_j,
                                       self.nbr_hist, p.partner_n, p.partner_gid,
                                       p.partner_hist)
        if need > MAX_PARTNERS:
            raise RuntimeError(f"a particle has {need} contacts, more than the "
                               f"{MAX_PARTNERS} tangential histories it can carry")

    def _select_ghosts(self) -> None:
        p, topo = self.p, self.topo
        n = p.n_own
        x = p.pos[:n, 0]
        if topo.left is not None:
            send_l = np.nonzero(x < topo.xlo + self.ghost_cut)[0]
        else:
            send_l = np.zeros(0, dtype=np.int64)
        if topo.right is not None:
            send_r = np.nonzero(x >= topo.xhi - self.ghost_cut)[0]
        else:
            send_r = np.zeros(0, dtype=np.int64)
        self.send_l, self.send_r = send_l, send_r
        self.shift_l = np.full(len(send_l), topo.shift_left)
        self.shift_r = np.full(len(send_r), topo.shift_right)
        rows = {}
        for tag, idx, shift in (("l", send_l, topo.shift_left), ("r", send_r, topo.shift_right)):
            d = {k: p.arrays[k][idx] for k in GHOST_FLOAT + GHOST_INT}
            d["pos"] = d["pos"].copy()
            d["pos"][:, 0] += shift
            rows[tag] = (_pack(d, GHOST_FLOAT, np.float64), _pack(d, GHOST_INT, np.int64))
        fl, fr = topo.exchange(rows["l"][0], rows["r"][0])
        il, ir = topo.exchange(rows["l"][1], rows["r"][1])
        self.n_from_left, self.n_from_right = len(fl), len(fr)
        ng = len(fl) + len(fr)
        p.reserve(n + ng)
        d: dict[str, np.ndarray] = {}
        _unpack(np.concatenate([fl, fr]), GHOST_FLOAT, d)
        _unpack(np.concatenate([il, ir]), GHOST_INT, d)
        for k in GHOST_FLOAT + GHOST_INT:
            p.arrays[k][n:n + ng] = d[k]
        p.n_ghost = ng
        # Ghost rows [from left | from right]; on one rank these are images of own rows.
        self.local_src = np.concatenate([send_r, send_l]).astype(np.int64)
        self.local_shift = np.concatenate([self.shift_r, self.shift_l])
        # One send buffer [to left | to right | vote] and one receive buffer
        # [from right | from left | vote]: with two ranks they travel as one message.
        nl, nr, fl_n, fr_n = len(send_l), len(send_r), self.n_from_left, self.n_from_right
        self._send = np.zeros(9 * (nl + nr) + 1)
        self._recv = np.zeros(9 * (fr_n + fl_n) + 1)
        self._buf_l = self._send[: 9 * nl].reshape(nl, 9)
        self._buf_r = self._send[9 * nl: 9 * (nl + nr)].reshape(nr, 9)
        self._recv_r = self._recv[: 9 * fr_n].reshape(fr_n, 9)
        self._recv_l = self._recv[9 * fr_n: 9 * (fr_n + fl_n)].reshape(fl_n, 9)

    # ------------------------------------------------------------------ stepping
    def _update_ghosts(self, disp2: float) -> bool:
        """Refresh the ghosts and vote on a rebuild; True if some rank needs one.

        ``disp2`` is this rank's largest squared displacement since the last list build.
        With two ranks the vote rides in the ghost message (each rank then knows both
        values); with more, it is a reduction.
        """
        p, topo = self.p, self.topo
        K.pack_ghost_state(self.send_l, self.shift_l, self.send_r, self.shift_r, p.pos,
                           p.vel_c, p.omega_c, self._buf_l, self._buf_r)
        if topo.size == 2:
            self._send[-1] = disp2
            topo.sendrecv_whole(self._send, self._recv)
            worst = max(disp2, self._recv[-1])
        else:
            topo.sendrecv_fixed(self._buf_l, self._buf_r, self._recv_l, self._recv_r)
            worst = topo.max(disp2)
        K.unpack_ghost_state(p.n_own, self._recv_l, self._recv_r, p.pos, p.vel_c, p.omega_c)
        return worst > (0.5 * self.skin) ** 2

    def _kernel_args(self) -> tuple:
        p, t, w = self.p, self.tables, self.walls
        return (p.n_own, p.n_ghost, p.pos, p.vel, p.vel_c, p.omega, p.omega_c, p.force, p.torque,
                p.force_out, p.ext_force, p.ext_torque, p.radius, p.species, self.mass_s,
                self.inv_mass_s, self.inv_inertia_s, t.k_n, t.k_t, t.eta_n, t.eta_t,
                t.friction, self.gravity, self.dt, self.nbr_start, self.nbr_j, self.nbr_hist,
                self.wall_start, self.wall_tri, w.points, w.normals, w.corner_vertex,
                w.edge_neighbour_dir, w.vertex_start, w.vertex_dir, p.slot_n, p.slot_hist,
                p.pos_ref, self.energy_local, self._scratch_f, self._scratch_i)

    def run(self, n_steps: int) -> None:
        """Advance ``n_steps`` time steps (collective over the ranks).

        ``self.timers`` accumulates wall time (s) by phase: ``contacts`` (the step kernel),
        ``exchange`` (ghost messages and the rebuild vote), ``rebuild``.
        """
        if not self._built:
            self.rebuild()
        half_skin2 = (0.5 * self.skin) ** 2
        n_steps = int(n_steps)
        timers = self.timers
        clock = time.perf_counter
        if not self.topo.parallel:
            # one rank: the loop stays compiled until a list rebuild is due
            done = 0
            while done < n_steps:
                t0 = clock()
                k = K.run_serial(n_steps - done, half_skin2, self.local_src, self.local_shift,
                                 *self._args)
                t1 = clock()
                timers["contacts"] += t1 - t0
                done += k
                self.step_count += k
                self.time += k * self.dt
                if self._moved_too_far(half_skin2):
                    self.rebuild()
                    timers["rebuild"] += clock() - t1
            return
        for _ in range(n_steps):
            # The vote on the last step's displacement travels with this step's ghosts;
            # on a rebuild the ghosts come fresh from the rebuild itself.
            t0 = clock()
            rebuild = self._update_ghosts(self._disp2)
            t1 = clock()
            timers["exchange"] += t1 - t0
            if rebuild:
                self.rebuild()
                t0 = clock()
                timers["rebuild"] += t0 - t1
                t1 = t0
            self._disp2 = K.step(*self._args)
            timers["contacts"] += clock() - t1
            self.step_count += 1
            self.time += self.dt

    def _moved_too_far(self, half_skin2: float) -> bool:
        n = self.p.n_own
        d = self.p.pos[:n] - self.p.pos_ref[:n]
        return n > 0 and float(np.max(np.einsum("ij,ij->i", d, d))) > half_skin2

    # ------------------------------------------------------------------ diagnostics
    def energy(self) -> dict[str, float]:
        """Energies (J) at the level of the last step's force evaluation, summed over ranks."""
        e = self.topo.sum(self.energy_local)
        return {"kinetic": float(e[0]), "rotational": float(e[1]),
                "gravitational": float(e[2]), "elastic": float(e[3]),
                "total": float(e.sum())}

    def momentum(self) -> np.ndarray:
        """Total linear momentum (kg m/s) at the half step, summed over ranks."""
        n = self.p.n_own
        m = self.mass_s[self.p.species[:n]]
        return self.topo.sum((m[:, None] * self.p.vel[:n]).sum(axis=0))

    def kinetic_energy(self) -> float:
        n = self.p.n_own
        m = self.mass_s[self.p.species[:n]]
        return float(self.topo.sum(np.array([0.5 * np.sum(m * np.sum(self.p.vel_c[:n] ** 2,
                                                                         axis=1))]))[0])

    @property
    def n_particles(self) -> int:
        return int(self.topo.sum(np.array([float(self.p.n_own)]))[0])

    def gather(self) -> dict[str, np.ndarray] | None:
        """All particles on rank 0, sorted by global id: gid, species, radius, pos, vel, omega.

        ``vel`` and ``omega`` are the contact (full-step) estimates v_c, ω_c.
        """
        n = self.p.n_own
        p = self.p
        rows = np.concatenate([p.gid[:n, None].astype(np.float64),
                               p.species[:n, None].astype(np.float64), p.radius[:n, None],
                               p.pos[:n], p.vel_c[:n], p.omega_c[:n], p.force_out[:n]],
                              axis=1)
        allrows = self.topo.gather_rows(rows)
        if allrows is None:
            return None
        allrows = allrows[np.argsort(allrows[:, 0], kind="stable")]
        return {"gid": allrows[:, 0].astype(np.int64), "species": allrows[:, 1].astype(np.int64),
                "radius": allrows[:, 2], "pos": allrows[:, 3:6], "vel": allrows[:, 6:9],
                "omega": allrows[:, 9:12], "force": allrows[:, 12:15]}
