"""DemSystem: the particles of one rank, their neighbour lists and the time loop.

Storage is in :mod:`solver.dem.particles`, ghosts and migration in :mod:`solver.dem.ghosts`.

Data flow per step: ghost state in (copy or MPI) -> fused contact + integration kernel ->
displacement check; when some particle has moved more than half the skin anywhere, every
rank rebuilds together: histories to per-particle tables, periodic wrap, migration, sort by
cell, ghost selection, Verlet and wall lists.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from solver.dem import kernels as K
from solver.dem.contact import ContactModel, PairTables, Species, default_time_step, pair_tables
from solver.dem.ghosts import GhostsAndMigration
from solver.dem.particles import (
    FIELDS,
    MAX_PARTNERS,
    RESET_FIELDS,
    DemState,
    ParticleBox,
    ParticleStore,
    contact_range,
    default_skin,
)
from solver.dem.walls import WallMesh, WallTriangles, no_walls, prepare_triangles
from solver.parallel.comm import Communicator
from solver.parallel.compiled import ghost_swap
from solver.parallel.slab import SlabTopology


class DemSystem(GhostsAndMigration):
    """The DEM state of one rank and its time loop.

    Parameters
    ----------
    species : particle species (diameter m, density kg/m³)
    contact : contact law parameters
    box : the particles' extent along x (the decomposed, usually periodic, axis)
    walls : wall surface, or None
    gravity : (3,) m/s²
    dt : time step (s); default t_c / steps_per_contact of the stiffest pair
    steps_per_contact : steps per shortest contact duration when dt is not given (20)
    skin : Verlet skin (m); default 0.25 of the smallest diameter
    comm : mpi4py communicator for a slab decomposition along x, or None
    slab_bounds : (N + 1,) slab edges along x for N ranks, m, from box.x0 to
        box.x0 + box.length (e.g. :func:`solver.coupling.layout.colocated_box`, which puts
        them at the liquid's dual-cell faces); None: N equal slabs
    """

    def __init__(self, species: list[Species], contact: ContactModel, box: ParticleBox,
                 walls: WallMesh | None = None, gravity=(0.0, 0.0, -9.81),
                 dt: float | None = None, skin: float | None = None,
                 comm: Communicator | None = None,
                 steps_per_contact: int = 20,
                 slab_bounds: Sequence[float] | None = None):
        if not species:
            raise ValueError("at least one particle species is needed")
        self.species = list(species)
        self.contact = contact
        self.box = box
        self.tables: PairTables = pair_tables(self.species, contact)
        self._dt = (float(dt) if dt is not None
                    else default_time_step(self.tables, 1.0 / steps_per_contact))
        if not self._dt > 0.0:
            raise ValueError(f"time step must be > 0, got {self._dt}")
        diameters = [s.diameter for s in self.species]
        dmax = max(diameters)
        self.skin = float(skin) if skin is not None else default_skin(diameters)
        self.gravity = np.asarray(gravity, dtype=np.float64)
        self.topo = SlabTopology(box.x0, box.length, box.periodic, comm, bounds=slab_bounds)
        # Two ranks step without returning to Python between steps (None: the Python loop,
        # which more ranks take, or SEGSIM_COMPILED_EXCHANGE=0).
        swap = ghost_swap(comm) if self.topo.parallel else None
        self._two_rank_run = None if swap is None else K.two_rank_loop(*swap)
        self._loop_timers = np.zeros(2)
        self.ghost_cut = contact_range(diameters, self.skin)
        if self.topo.width < 2.0 * self.ghost_cut and (self.topo.parallel or box.periodic):
            raise ValueError(
                f"the narrowest slab, {self.topo.width:.4g} m wide, is less than twice the "
                f"contact range {self.ghost_cut:.4g} m: use fewer ranks or a longer domain")
        self.cell = dmax + self.skin
        reach = 0.5 * dmax + self.skin
        self.walls: WallTriangles = (
            prepare_triangles(walls, x0=box.x0,
                              length=box.length if box.periodic else None, reach=reach)
            if walls is not None else no_walls())
        if self.walls.count:   # the walls' box, a cell wider (fixed: not recomputed per list)
            corners = self.walls.points.reshape(-1, 3)
            self._walls_lo = corners.min(axis=0) - self.cell
            self._walls_hi = corners.max(axis=0) + self.cell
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
        self.wall_plane_start = np.zeros(1, dtype=np.int64)
        self.wall_plane = np.zeros((0, K.PLANE_WIDTH))
        self._built = False
        # True after restore()/state(): the next rebuild keeps the partner tables as they
        # are (they hold the springs) instead of refolding lists that no longer match.
        self._keep_partners = False

    @property
    def compiled_loop(self) -> bool:
        """Whether :meth:`run` steps two ranks in compiled code (``kernels.two_rank_loop``)
        rather than in the Python loop, which exchanges through mpi4py."""
        return self._two_rank_run is not None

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
        if self.box.periodic:
            data["pos"][:, 0] = self.box.x0 + np.mod(data["pos"][:, 0] - self.box.x0,
                                                         self.box.length)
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
        fields = self.topo.gather_fields(mine.fields)
        return None if fields is None else DemState(mine.time, mine.step_count, fields)

    def restore(self, state: DemState) -> None:
        """Replace the particles and the clock by a (global) :class:`DemState`.

        Every rank is given the whole state and keeps the particles of its slab, in the
        state's row order; the rank count may differ from the one that saved it (particles
        are redistributed by slab, with their gid and every field). The next step rebuilds
        the lists keeping the partner tables, so the tangential springs carry over.
        """
        missing = sorted(set(FIELDS) - set(state.fields) - set(RESET_FIELDS))
        if missing:
            raise ValueError(f"the state lacks the per-particle field(s) {missing}")
        n = state.n_particles
        data = {}
        for name, (dtype, shape) in FIELDS.items():
            if name not in state.fields:   # a RESET_FIELDS entry: zero (see its comment)
                data[name] = np.zeros((n, *shape), dtype=dtype)
                continue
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
    def _grid(self):
        p = self.p
        n_tot = p.n_own + p.n_ghost
        pts = p.pos[:n_tot]
        lo = pts.min(axis=0) - self.cell if n_tot else np.zeros(3)
        hi = pts.max(axis=0) + self.cell if n_tot else np.ones(3)
        if self.walls.count:
            lo = np.maximum(lo, self._walls_lo)
            hi = np.minimum(hi, self._walls_hi)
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
        w = self.walls
        cand_start, cand_tri = K.build_wall_list(
            p.n_own, p.pos, p.radius, self.skin, w.points, origin, inv_h, dims)
        # Each particle's faces as plane entries (flat patches) and general triangles.
        self.wall_plane_start, self.wall_plane, self.wall_start, self.wall_tri = (
            K.classify_wall_entries(p.n_own, p.pos, p.radius, self.skin, cand_start, cand_tri,
                                    w.points, w.normals, w.offset, w.edge_inward, w.edge_kind,
                                    w.edge_lift, w.corner_vertex, w.vertex_start,
                                    w.vertex_dir, w.vertex_flat, w.patch))
        # A particle with no wall entry cannot touch a wall before the next rebuild: its
        # wall springs end here (the step only visits particles near walls).
        far = np.nonzero((np.diff(self.wall_start) == 0)
                         & (np.diff(self.wall_plane_start) == 0))[0]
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

    # ------------------------------------------------------------------ stepping
    def _kernel_args(self) -> tuple:
        p, t, w = self.p, self.tables, self.walls
        return (p.n_own, p.n_ghost, p.pos, p.vel, p.vel_c, p.omega, p.omega_c, p.force, p.torque,
                p.force_out, p.ext_force, p.ext_torque, p.radius, p.species, p.fixed, self.mass_s,
                self.inv_mass_s, self.inv_inertia_s, t.law, self.gravity, self.dt,
                self.nbr_start, self.nbr_j, self.nbr_hist,
                self.wall_plane_start, self.wall_plane, self.wall_start, self.wall_tri,
                w.points, w.normals, w.corner_vertex, w.edge_neighbour_dir, w.vertex_start,
                w.vertex_dir, p.slot_n, p.slot_hist,
                p.pos_ref, self.energy_local, self._scratch_f, self._scratch_i)

    def advance(self, n_steps: int) -> None:
        """:meth:`run`: what a ``solver.simulation.Simulation`` calls on its model."""
        self.run(n_steps)

    def hold(self, n_steps: int) -> None:
        """Advance the clock by ``n_steps`` steps without moving the particles: they stay
        where they are, at rest (velocities and spins zeroed), their contacts and contact
        history kept, so that a :meth:`run` after it starts from the same packing. What a
        held bed does while the liquid spins up over it (``bed.hold_time``)."""
        if not self._built:
            self.rebuild()
        p, n = self.p, self.p.n_own
        for name in ("vel", "vel_c", "omega", "omega_c"):
            getattr(p, name)[:n] = 0.0
        self.step_count += int(n_steps)
        self.time += int(n_steps) * self.dt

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
        if self._two_rank_run is not None:
            self._run_two_ranks(n_steps, half_skin2)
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

    def _run_two_ranks(self, n_steps: int, half_skin2: float) -> None:
        """:meth:`run`'s loop on two ranks, compiled with its ghost swap: the same steps,
        votes and rebuilds as the Python loop below it, which their kernels share."""
        timers, clock, acc = self.timers, time.perf_counter, self._loop_timers
        done = 0
        while done < n_steps:
            acc[:] = 0.0
            k, self._disp2, self.time, due = self._two_rank_run(
                n_steps - done, half_skin2, self._disp2, self.time, 1 - self.topo.rank,
                self.send_l, self.shift_l, self.send_r, self.shift_r, self._send,
                self._recv, self._buf_l, self._buf_r, self._recv_l, self._recv_r, acc,
                *self._args)
            timers["exchange"] += acc[0]
            timers["contacts"] += acc[1]
            done += k
            self.step_count += k
            if due:   # as the Python loop: rebuild (fresh ghosts), then this step
                t0 = clock()
                self.rebuild()
                t1 = clock()
                timers["rebuild"] += t1 - t0
                self._disp2 = K.step(*self._args)
                timers["contacts"] += clock() - t1
                done += 1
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

    def gather(self, extra: Sequence[str] = ()) -> dict[str, np.ndarray] | None:
        """All particles on rank 0, sorted by global id: gid, species, radius, pos, vel,
        omega, force, and the float fields of :data:`FIELDS` named in ``extra`` (by name).

        ``vel`` and ``omega`` are the contact (full-step) estimates v_c, ω_c; ``force`` is
        ``force_out``. One gather (collective) whatever ``extra`` holds.
        """
        n = self.p.n_own
        p = self.p
        widths = []
        for name in extra:
            dtype, shape = FIELDS[name]
            if dtype is not np.float64:
                raise ValueError(f"gather: {name!r} is not a float field")
            widths.append(int(np.prod(shape)) if shape else 1)
        rows = np.concatenate([p.gid[:n, None].astype(np.float64),
                               p.species[:n, None].astype(np.float64), p.radius[:n, None],
                               p.pos[:n], p.vel_c[:n], p.omega_c[:n], p.force_out[:n],
                               *(p.arrays[name][:n].reshape(n, w)
                                 for name, w in zip(extra, widths, strict=True))],
                              axis=1)
        allrows = self.topo.gather_rows(rows)
        if allrows is None:
            return None
        allrows = allrows[np.argsort(allrows[:, 0], kind="stable")]
        out = {"gid": allrows[:, 0].astype(np.int64), "species": allrows[:, 1].astype(np.int64),
               "radius": allrows[:, 2], "pos": allrows[:, 3:6], "vel": allrows[:, 6:9],
               "omega": allrows[:, 9:12], "force": allrows[:, 12:15]}
        c = 15
        for name, w in zip(extra, widths, strict=True):
            out[name] = allrows[:, c:c + w].reshape((len(allrows), *FIELDS[name][1]))
            c += w
        return out
