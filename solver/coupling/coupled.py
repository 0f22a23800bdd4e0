"""The coupled time step: one liquid step, then its DEM sub-steps (docs/model.md §4).

One coupled step t^n → t^{n+1} = t^n + Δt_f, Δt_f = n_sub Δt_DEM:

1. Liquid: the step with the particles' averages over the previous interval, its liquid
   fraction Φ = max(Φ_min, 1 − C̄) at t^{n+1} (C̄ V = the kernel-deposited solid volume,
   averaged over the interval's force updates) and the momentum source R̄ (the reaction
   to the fluid forces the particles felt, averaged over the interval). Its fields at
   t^{n+1} are stacked for sampling (``sampling.node_fields``).
2. Particles: n_sub DEM steps in ``force_updates`` equal chunks. Before each chunk the
   fluid forces are evaluated at the particle centres with the liquid's fields
   interpolated linearly in time between t^n and t^{n+1} at the chunk's midpoint, and
   held over the chunk as the particles' external force (``ext_force``, ``ext_torque``).
   The slowest-relaxing force here, drag, has a particle response time of tens of ms in
   the reference case, against chunks of a fraction of a millisecond.
3. After each chunk the reaction is deposited at the particles' new positions: minus the
   drag, lift and added-mass force each particle felt. The added mass is implicit: the
   DEM integrates with the effective mass m + C_A ρf V_p (gravity still acts on m), and
   the particle's acceleration over the chunk, Δv / τ, completes the added-mass force
   C_A ρf V_p (Du_f/Dt − dv/dt) that goes back.

The pressure the liquid solves is the dynamic part (the drive is a body force, there is
no hydrostatic term), so the pressure-gradient force adds the drive and buoyancy:
F_p = −V_p ∇p + ρf V_p (F(t) − g). It is not returned through R: the liquid's own
−Φ∇p and drive terms already carry the mixture's share.

Momentum: every impulse a particle gets from drag, lift and added mass reaches the
liquid, as R, in the next liquid step (one interval later); :meth:`Coupling.pending_impulse`
is what is in flight, so liquid + particles + pending is conserved by the exchange.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from solver.coupling.deposition import Deposition
from solver.coupling.forces import ADDED_MASS, fluid_forces
from solver.coupling.sampling import (
    LIQUID_FRACTION,
    MATERIAL_DERIVATIVE,
    PRESSURE_GRADIENT,
    VELOCITY,
    VORTICITY,
    ParticleLocator,
    node_fields,
    sample,
)

if TYPE_CHECKING:
    from solver.dem.system import DemSystem
    from solver.fluid.solver import FluidSolver
    from solver.grid.domain import PeriodicGrid

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CouplingConfig:
    """How the phases are coupled.

    substeps : n_sub, DEM steps per liquid step.
    force_updates : fluid-force evaluations per liquid step (divides ``substeps``).
    bandwidth : smoothing-kernel bandwidth b (m); the kernel is a Gaussian of standard
        deviation b/√2 (SediFoam's diffusion for pseudo-time b²/4). Default 6 mm:
        SediFoam's default, two large diameters, and an averaging volume holding ~10
        grains as Lethe recommends.
    min_liquid_fraction : Φ_min, the floor of the liquid fraction the liquid and the
        drag law see (0.3: SediFoam's largest solid fraction, 0.7; a random packing of
        spheres is 0.36).
    two_way : False for one-way coupling (the liquid does not feel the particles).
    pressure_gradient, drag, added_mass, saffman, magnus, torque : the force terms.
    added_mass_coefficient : C_A.
    """

    substeps: int = 50
    force_updates: int = 5
    bandwidth: float = 6e-3
    min_liquid_fraction: float = 0.3
    two_way: bool = True
    pressure_gradient: bool = True
    drag: bool = True
    added_mass: bool = True
    saffman: bool = True
    magnus: bool = True
    torque: bool = True
    added_mass_coefficient: float = ADDED_MASS

    def __post_init__(self):
        if self.substeps < 1:
            raise ValueError(f"coupling.substeps must be >= 1, got {self.substeps}")
        if self.force_updates < 1 or self.substeps % self.force_updates:
            raise ValueError(f"coupling.force_updates ({self.force_updates}) must divide "
                             f"coupling.substeps ({self.substeps})")
        if not 0.0 < self.min_liquid_fraction < 1.0:
            raise ValueError("coupling.min_liquid_fraction must be in (0, 1), got "
                             f"{self.min_liquid_fraction}")
        if self.added_mass_coefficient < 0.0:
            raise ValueError("coupling.added_mass_coefficient must be >= 0")


class Coupling:
    """The coupled step of one rank: its particles and its liquid block.

    Parameters
    ----------
    grid : the whole periodic grid (the liquid's nodes, m).
    particles : this rank's DEM system; its gravity is the model's.
    liquid : this rank's liquid block.
    config : see :class:`CouplingConfig`.
    """

    def __init__(self, grid: PeriodicGrid, particles: DemSystem, liquid: FluidSolver,
                 config: CouplingConfig | None = None):
        self.cfg = config or CouplingConfig()
        self.particles = particles
        self.liquid = liquid
        self.dt = self.cfg.substeps * particles.dt
        g = liquid.g
        self.locator = ParticleLocator(grid, g.i_offset, g.ni, g.halo)
        self.deposition = Deposition(grid, g, liquid.ex, self.cfg.bandwidth)
        diam = np.array([s.diameter for s in particles.species])
        self.diameter_s = diam
        self.volume_s = np.pi / 6.0 * diam**3
        rho = liquid.cfg.rho
        self.added_mass_s = (self.cfg.added_mass_coefficient * rho * self.volume_s
                             if self.cfg.added_mass else np.zeros_like(diam))
        # the DEM keeps gravity mass and inertia apart: inertia m + C_A ρf V_p
        particles.inv_mass_s[:] = 1.0 / (particles.mass_s + self.added_mass_s)
        self.steps = 0
        self.fields_now: np.ndarray | None = None
        self.solid_mean: np.ndarray | None = None
        self.source_mean: np.ndarray | None = None
        self.overpacked_steps = 0
        #: (3,) momentum handed to the liquid as R so far, kg m/s (all ranks)
        self.impulse_to_liquid = np.zeros(3)
        self.diagnostics: dict[str, float] = {}
        self.timers = {"liquid": 0.0, "dem": 0.0, "coupling": 0.0}
        self._located: tuple[int, np.ndarray, np.ndarray] | None = None

    # -- particle helpers -----------------------------------------------------------------
    def _rows(self):
        p = self.particles.p
        n = p.n_own
        return p, n, p.species[:n]

    def _locate(self) -> tuple[np.ndarray, np.ndarray]:
        """Cells and local coordinates of the owned particles (cached per DEM step)."""
        key = self.particles.step_count
        if self._located is None or self._located[0] != key:
            p, n, _ = self._rows()
            fluid_cell = p.fluid_cell[:n]
            cells, xi = self.locator.locate(p.pos[:n], fluid_cell)
            self._located = (key, cells, xi)
        return self._located[1], self._located[2]

    def _deposit(self, force_on_liquid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p, n, species = self._rows()
        cells, _ = self._locate()
        return self.deposition.deposit(p.pos[:n], self.volume_s[species], force_on_liquid,
                                       cells)

    def _liquid_fraction(self, solid: np.ndarray) -> np.ndarray:
        """Φ (NI, nj, nk), halo filled, from owned solid volumes; counts over-packing."""
        g = self.liquid.g
        phi_min = self.cfg.min_liquid_fraction
        raw = 1.0 - solid / g.volume[g.owned]
        over = int(self.liquid.ex.sum(float(np.count_nonzero(raw < phi_min))))
        self.diagnostics["overpacked_nodes"] = over
        self.diagnostics["min_liquid_fraction"] = float(-self.liquid.ex.max(float(-raw.min())))
        if over:
            if self.overpacked_steps == 0 and self.liquid.ex.rank == 0:
                log.warning("%d liquid node(s) over-packed (1 - C < %.3g): the liquid "
                            "fraction is clipped there (said once per run; counted in the "
                            "step diagnostics)", over, phi_min)
            self.overpacked_steps += 1
        phi = np.ones(g.shape)
        phi[g.owned] = np.clip(raw, phi_min, 1.0)
        self.liquid.fill(phi)
        return phi

    # -- the step ---------------------------------------------------------------------------
    def start(self) -> None:
        """The liquid fraction of the initial particles, and the liquid's fields at t^0."""
        if not self.particles._built:
            self.particles.rebuild()
        solid, _ = self._deposit(np.zeros((self.particles.p.n_own, 3)))
        self.solid_mean = solid
        self.source_mean = np.zeros((3,) + solid.shape)
        if self.cfg.two_way:
            self.liquid.set_liquid_fraction(self._liquid_fraction(solid))
        self.fields_now = node_fields(self.liquid, None, self.dt)

    def step(self) -> None:
        """One coupled step (collective over the ranks)."""
        import time

        clock = time.perf_counter
        if self.fields_now is None:
            self.start()
        cfg, liquid, dem = self.cfg, self.liquid, self.particles
        t0 = clock()
        u_before = liquid.u.copy()
        if cfg.two_way:
            g = liquid.g
            source = np.zeros((3,) + g.shape)
            source[:, g.owned] = self.source_mean / g.volume[g.owned]
            liquid.fill(source)
            liquid.source = source
            self.impulse_to_liquid += self.dt * np.asarray(
                liquid.ex.sum(self.source_mean.sum(axis=(1, 2, 3))))
            liquid.step(self.dt, liquid_fraction_new=self._liquid_fraction(self.solid_mean))
        else:
            liquid.step(self.dt)
        fields_next = node_fields(liquid, u_before, self.dt)
        t1 = clock()
        self.timers["liquid"] += t1 - t0

        chunk = cfg.substeps // cfg.force_updates
        tau = chunk * dem.dt
        solid_sum = np.zeros_like(self.solid_mean)
        source_sum = np.zeros_like(self.source_mean)
        t_start = dem.time
        for c in range(cfg.force_updates):
            ta = clock()
            s = (c + 0.5) / cfg.force_updates
            self._set_forces(self.fields_now, fields_next, s, t_start + (c + 0.5) * tau)
            tb = clock()
            dem.run(chunk)
            tc = clock()
            p, n, species = self._rows()
            # what the particle felt from drag, lift and added mass over the chunk
            felt = (p.coupling_force[:n]
                    - self.added_mass_s[species, None] * (p.vel[:n] - p.vel_ref[:n]) / tau)
            solid, source = self._deposit(-felt)
            solid_sum += solid
            source_sum += source
            self.timers["dem"] += tc - tb
            self.timers["coupling"] += (tb - ta) + (clock() - tc)
        self.solid_mean = solid_sum / cfg.force_updates
        self.source_mean = source_sum / cfg.force_updates
        self.fields_now = fields_next
        self.steps += 1

    def _set_forces(self, level_a: np.ndarray, level_b: np.ndarray, s: float,
                    t: float) -> None:
        """Fluid forces on the owned particles at time weight ``s`` between two levels."""
        cfg = self.cfg
        p, n, species = self._rows()
        cells, xi = self._locate()
        local = self.locator.local_cells(cells)
        f = (1.0 - s) * sample(level_a, local, xi) + s * sample(level_b, local, xi)
        rho = self.liquid.cfg.rho
        mu = rho * self.liquid.cfg.nu
        vp = self.volume_s[species, None]
        phi = np.clip(f[:, LIQUID_FRACTION], cfg.min_liquid_fraction, 1.0)
        slip = np.ascontiguousarray(f[:, VELOCITY] - p.vel_c[:n])
        interaction = np.zeros((n, 3))
        torque = np.zeros((n, 3))
        fluid_forces(slip, np.ascontiguousarray(f[:, VORTICITY]),
                     np.ascontiguousarray(p.omega_c[:n]), np.ascontiguousarray(phi),
                     self.diameter_s[species], rho, mu, interaction, torque, cfg.drag,
                     cfg.saffman, cfg.magnus, cfg.torque)
        if cfg.added_mass:     # explicit part C_A ρf V_p Du_f/Dt; dv/dt is in the mass
            interaction += self.added_mass_s[species, None] * f[:, MATERIAL_DERIVATIVE]
        ext = interaction.copy()
        if cfg.pressure_gradient:
            drive = np.asarray(self.liquid.drive(t), dtype=float)
            ext += vp * (-f[:, PRESSURE_GRADIENT] + rho * (drive - self.particles.gravity))
        p.ext_force[:n] = ext
        p.ext_torque[:n] = torque
        p.coupling_force[:n] = interaction
        p.vel_ref[:n] = p.vel[:n]

    # -- diagnostics ------------------------------------------------------------------------
    def pending_impulse(self) -> np.ndarray:
        """(3,) momentum the particles have given and the liquid not yet got, kg m/s."""
        return self.liquid.ex.sum(self.source_mean.sum(axis=(1, 2, 3))) * self.dt

    # -- restart ----------------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        """This rank's coupling memory (copies); the particles carry their own part."""
        return {"steps": self.steps, "overpacked_steps": self.overpacked_steps,
                "impulse_to_liquid": self.impulse_to_liquid.copy(),
                "fields_now": None if self.fields_now is None else self.fields_now.copy(),
                "solid_mean": None if self.solid_mean is None else self.solid_mean.copy(),
                "source_mean": None if self.source_mean is None else self.source_mean.copy()}

    def restore(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state` of a coupling on the same decomposition."""
        self.steps = int(state["steps"])
        self.overpacked_steps = int(state["overpacked_steps"])
        self.impulse_to_liquid = np.array(state["impulse_to_liquid"], dtype=float)
        for name in ("fields_now", "solid_mean", "source_mean"):
            a = state[name]
            setattr(self, name, None if a is None else np.array(a, dtype=float))
        self._located = None
