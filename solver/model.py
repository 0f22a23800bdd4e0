"""What is simulated: the grid, its walls, the particles and (optionally) the liquid.

A :class:`Model` is built from a case spec by :func:`solver.cases.setup.build_model` and
advanced by a :class:`solver.simulation.Simulation`. It owns the phases and the clock they
share, and :meth:`Model.state` / :meth:`Model.restore` carry everything a bit-for-bit resume
needs. With both phases the model steps them through :class:`solver.coupling.coupled.Coupling`
(one model step = one liquid step and its DEM sub-steps). In the phase-concurrent layout
(:class:`solver.coupling.concurrent.ConcurrentCoupling`, given as ``stepper``) a rank holds
one phase, the particles or its liquid block, and the stepper runs it against the partner
rank that holds the other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from solver.coupling.concurrent import ConcurrentCoupling
    from solver.coupling.coupled import Coupling, CouplingConfig
    from solver.dem.particles import DemState
    from solver.dem.system import DemSystem
    from solver.dem.walls import WallMesh
    from solver.fluid.solver import FluidSolver
    from solver.grid.domain import PeriodicGrid


@dataclass
class ModelState:
    """A model's state at one step.

    ``particles``: the global particle state (gathered on rank 0 by :meth:`Model.state`,
    None on the other ranks; restorable on any rank count). ``liquid``: this rank's
    ``FluidSolver.state()`` (restorable on the same decomposition only); ``coupling``: this
    rank's ``Coupling.state()`` (same). In the phase-concurrent layout a liquid rank has
    ``liquid`` and a particle rank none; the particles are gathered on world rank 0, a
    particle rank.
    """

    time: float
    step_count: int
    particles: DemState | None = None
    liquid: dict[str, Any] | None = None
    coupling: dict[str, Any] | None = None


class Model:
    """The phases of a case on this rank, sharing one clock.

    Parameters
    ----------
    grid : the boundary-fitted grid of the whole periodic pipe (m).
    walls : the grid's wall faces as the DEM sees them.
    particles : the DEM system (None for a liquid-only model).
    liquid : the liquid solver of this rank's block (None for a DEM-only model).
    liquid_dt : the liquid's step (s) when there are no particles to set the step.
    coupling : how particles and liquid are coupled when there are both (default
        :class:`~solver.coupling.coupled.CouplingConfig`); the liquid's step is then
        ``coupling.substeps`` DEM steps.
    stepper : the phase-concurrent coupled step of this rank
        (:class:`~solver.coupling.concurrent.ConcurrentCoupling`); then exactly one of
        ``particles`` and ``liquid`` is given: the phase the stepper runs on this rank.
    """

    def __init__(self, grid: PeriodicGrid, walls: WallMesh | None = None,
                 particles: DemSystem | None = None, liquid: FluidSolver | None = None,
                 liquid_dt: float | None = None, coupling: CouplingConfig | None = None,
                 stepper: ConcurrentCoupling | None = None):
        if particles is None and liquid is None:
            raise ValueError("a model needs particles, a liquid, or both")
        self.coupling: Coupling | ConcurrentCoupling | None = None
        if stepper is not None:
            if stepper.particles is not particles or stepper.liquid is not liquid:
                raise ValueError("the stepper must run this rank's own phase")
            self.coupling = stepper
        elif particles is not None and liquid is not None:
            from solver.coupling.coupled import Coupling

            self.coupling = Coupling(grid, particles, liquid, coupling)
        elif liquid is not None and not (liquid_dt and liquid_dt > 0.0):
            raise ValueError("a liquid-only model needs liquid_dt > 0 (s)")
        self.grid = grid
        self.walls = walls
        self.particles = particles
        self.liquid = liquid
        self._liquid_dt = liquid_dt
        self._liquid_steps = 0

    # -- the clock ------------------------------------------------------------------------
    @property
    def dt(self) -> float:
        """The model's time step (s): the coupled (liquid) step, the DEM step of a DEM-only
        model, or the liquid's of a liquid-only one."""
        if self.coupling is not None:
            return self.coupling.dt
        return self.particles.dt if self.particles is not None else float(self._liquid_dt)

    @property
    def time(self) -> float:
        if self.coupling is not None:
            return self.coupling.time
        return self.particles.time if self.particles is not None else self.liquid.t

    @property
    def step_count(self) -> int:
        if self.coupling is not None:
            return self.coupling.steps
        return self.particles.step_count if self.particles is not None else self._liquid_steps

    def advance(self, n_steps: int) -> None:
        """Take ``n_steps`` steps of :attr:`dt` (collective over the model's ranks)."""
        if self.coupling is not None:
            for _ in range(int(n_steps)):
                self.coupling.step()
            return
        if self.particles is not None:
            self.particles.run(n_steps)
            return
        for _ in range(n_steps):
            self.liquid.step(self._liquid_dt)
            self._liquid_steps += 1

    # -- restart --------------------------------------------------------------------------
    def state(self) -> ModelState:
        """Everything a bitwise resume needs (collective: every rank calls it)."""
        return ModelState(
            self.time, self.step_count,
            particles=None if self.particles is None else self.particles.gather_state(),
            liquid=None if self.liquid is None else self.liquid.state(),
            coupling=None if self.coupling is None else self.coupling.state())

    def restore(self, state: ModelState) -> None:
        """Continue from ``state``: the particle part given whole to every rank."""
        split = self.coupling is not None and self.coupling.phases_split
        # a liquid rank of the concurrent layout may be handed the particles (restart
        # code broadcasts them to every rank): its partner ranks restore them
        if (self.particles is None) != (state.particles is None) and not (
                split and self.particles is None):
            raise ValueError("the state's particles do not match this model's")
        if (self.liquid is None) != (state.liquid is None):
            raise ValueError("the state's liquid does not match this model's")
        if self.particles is not None:
            self.particles.restore(state.particles)
        if self.liquid is not None:
            self.liquid.restore(state.liquid)
            self._liquid_steps = int(state.step_count)
        if self.coupling is not None:
            if state.coupling is None:
                raise ValueError("the state has no coupling memory for this coupled model")
            self.coupling.restore(state.coupling)

    # -- diagnostics ----------------------------------------------------------------------
    def _from_particles(self, value):
        """A particle-group value on every rank (the concurrent layout's liquid ranks)."""
        return value if self.coupling is None else self.coupling.share(value)

    @property
    def n_particles(self) -> int:
        """Particles in the whole domain (collective)."""
        n = 0 if self.particles is None else self.particles.n_particles
        return int(self._from_particles(n))

    def kinetic_energy(self) -> float:
        """Kinetic energy of all particles (J, collective)."""
        e = 0.0 if self.particles is None else self.particles.kinetic_energy()
        return float(self._from_particles(e))
