"""The case file schema: the one source of truth for what a ``CASE.toml`` may contain.

A case file is TOML. It is read with :mod:`tomllib`, checked field by field by the pydantic
models below (unknown fields are errors, every number has its physical bounds), and then
checked across fields (does the mix fit in the pipe, can the pipe be cut into that many
slabs). Any problem becomes one :class:`CaseError` whose message names the file and the
dotted path of the field, e.g. ``case.toml: species[1].diameter: must be > 0 (got -0.002)``.

Pydantic stays at this edge: :func:`to_species` and :func:`to_contact` turn a validated
:class:`CaseSpec` into the solver's frozen dataclasses; :mod:`solver.cases.setup` builds
the grid, walls and particles from it.

Units are SI throughout: m, kg/m³, s, N/m, J. docs/cli.md lists every field.
"""

from __future__ import annotations

import difflib
import json
import math
import os
import re
import tomllib
from collections.abc import Sequence
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from solver import reference

# The grid package's defaults, repeated as plain numbers so that validating a case does not
# import numpy-heavy modules; tests/cases/test_case_schema.py checks that they agree.
N_CROSS, N_AXIAL, FIRST_CELL = 32, 48, 1.0e-3
#: and the coupling's eddy-lifetime constant C_L and isotropic variances σ²/k
#: (solver.coupling.dispersion).
LIFETIME_CONSTANT = 0.15
ISOTROPIC_VARIANCES = (2.0 / 3.0, 2.0 / 3.0, 2.0 / 3.0)

if TYPE_CHECKING:
    from solver.dem.contact import ContactModel, Species

# Densest random packing of spheres: a mix whose solid volume exceeds this fraction of the
# pipe cannot be placed at all (the insertion itself may give up earlier, see run-time).
RANDOM_PACKING_LIMIT = 0.64

PositiveFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegativeFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Restitution = Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)]
Name = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")]


class CaseError(ValueError):
    """An invalid case file (or option); the message names the file and the field.

    ``problems``: the same as (dotted field, message) pairs, where known (for callers that
    report them one by one, such as the HTTP service).
    """

    def __init__(self, message: str, problems: list[tuple[str, str]] | None = None):
        super().__init__(message)
        self.problems = list(problems or [])


class _Section(BaseModel):
    # strict: TOML already types its values, so "5000" (a string) for a number is a mistake
    # worth reporting rather than coercing; ints are still accepted where floats are asked.
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class CaseSection(_Section):
    """``[case]``: what the case is called and which kind of run it is."""

    name: Name = Field(description="case name; also the default output directory name")
    kind: Literal["dem-settling", "oscillating-flow"] = Field(
        "dem-settling", description="dem-settling: DEM only, a bed settling in a pipe; "
                                    "oscillating-flow: a settled bed under the oscillating "
                                    "liquid flow, two-way coupled")
    description: str = Field("", description="free text, copied into the HDF5 file")


class GeometrySection(_Section):
    """``[geometry]``: the pipe (axis along x, horizontal; z up), periodic at both ends, and
    its boundary-fitted grid, whose wall cell faces are the DEM's walls."""

    pipe_diameter: PositiveFloat = Field(reference.PIPE_DIAMETER, le=10.0,
                                         description="inner diameter (m)")
    pipe_length: PositiveFloat = Field(reference.PIPE_LENGTH,
                                       description="length along the axis (m)", le=100.0)
    n_cross: Annotated[int, Field(ge=4, le=256)] = Field(
        N_CROSS, description="grid cells along each side of the section (4 n_cross wall faces "
                             "around the circumference)")
    n_axial: Annotated[int, Field(ge=4, le=4096)] = Field(
        N_AXIAL, description="grid cells along the axis")
    first_cell: PositiveFloat | None = Field(
        FIRST_CELL, le=1.0, description='wall-normal height of the first grid cell (m); '
                                        '"uniform" (null in JSON too): no clustering at the wall')

    @field_validator("first_cell", mode="before")
    @classmethod
    def _uniform_is_none(cls, v: Any) -> Any:
        # a case file cannot say null (TOML has none) and --set KEY=None restores the
        # default: "uniform" is the spelling both have, held as None like JSON's null
        return None if v == "uniform" else v


#: Fields that existed once, with what replaced them (named in the error message).
REMOVED_FIELDS = {
    ("geometry", "wall_faces_around"): "removed: the walls are the boundary grid's wall "
                                       "faces; set geometry.n_cross (4 n_cross faces around)",
    ("geometry", "wall_faces_along"): "removed: the walls are the boundary grid's wall "
                                      "faces; set geometry.n_axial (faces along the axis)",
}


class SpeciesSection(_Section):
    """One ``[[species]]`` entry: a particle size class."""

    name: Name
    diameter: PositiveFloat = Field(description="sphere diameter (m)", le=1.0)
    # le: beyond any solid, but a held bed's grains may be 100 times denser than quartz
    # (solver.studies.wave_friction)
    density: PositiveFloat = Field(description="particle density (kg/m³)", le=1e6)
    count: Annotated[int, Field(ge=0, le=10_000_000)] = Field(
        description="number of particles of this species")


class ContactSection(_Section):
    """``[contact]``: linear spring-dashpot with Coulomb friction (docs/model.md §3)."""

    k_n: PositiveFloat = Field(description="normal spring stiffness (N/m)", le=1e10)
    restitution: Restitution = Field(description="normal restitution, particle-particle")
    friction: NonNegativeFloat = Field(description="Coulomb friction μ, particle-particle", le=10.0)
    restitution_wall: Restitution | None = Field(
        None, description="normal restitution, particle-wall (default: restitution)")
    friction_wall: NonNegativeFloat | None = Field(
        None, description="Coulomb friction, particle-wall (default: friction)", le=10.0)
    k_t_ratio: NonNegativeFloat = Field(2.0 / 7.0, description="k_t / k_n", le=10.0)


#: Each output's interval (s) and its alternative per drive period, by field name.
CADENCES = {"metrics_interval": "metrics_per_period", "snapshot_interval": "snapshots_per_period",
            "checkpoint_interval": "checkpoints_per_period"}


class RunSection(_Section):
    """``[run]``: how long to run, how often to write, on how many ranks."""

    ranks: Annotated[int, Field(ge=1, le=1024)] | None = Field(
        None, description="MPI ranks (default: 2, capped at the machine's core count, for "
                          "segsim run, sweeps and the service alike)")
    end_time: PositiveFloat | None = Field(None, description="run for this long (s)", le=1e4)
    periods: PositiveFloat | None = Field(
        None, description="oscillating-flow: run for this many drive periods (t/T)", le=1e5)
    settle: bool = Field(False, description="dem-settling: run until the bed is at rest")
    max_time: PositiveFloat | None = Field(
        None, description="with settle: give up after this long (s); default 2.0", le=1e4)
    ke_per_particle: PositiveFloat | None = Field(
        None, description="with settle: 'at rest' threshold on the mean kinetic energy per "
                          "particle (J); default 1e-6 m g d of the lightest species", le=1.0)
    snapshot_interval: PositiveFloat = Field(0.02, description="time between snapshots (s)", le=1e4)
    metrics_interval: PositiveFloat | None = Field(
        None, description="oscillating-flow: time between segregation metrics (s); "
                          "default T/20, or snapshot_interval for a steady drive", le=1e4)
    checkpoint_interval: PositiveFloat = Field(
        0.05, description="time between checkpoints (s) that --resume continues from", le=1e4)
    metrics_per_period: PositiveFloat | None = Field(
        None, description="instead of metrics_interval: metrics this many times a drive "
                          "period, so that they follow the period when it changes", le=1e5)
    snapshots_per_period: PositiveFloat | None = Field(
        None, description="instead of snapshot_interval: snapshots this many times a period",
        le=1e5)
    checkpoints_per_period: PositiveFloat | None = Field(
        None, description="instead of checkpoint_interval: checkpoints this many times a "
                          "period", le=1e5)
    dt: PositiveFloat | None = Field(None, description="DEM time step (s); default t_c/20", le=1.0)
    seed: Annotated[int, Field(ge=0)] = Field(
        0, description="random seed of the insertion (and of the turbulent dispersion)",
        le=2**63 - 1)   # TOML's integers are 64-bit

    @model_validator(mode="after")
    def _one_stop_criterion(self) -> RunSection:
        given = [n for n in ("end_time", "periods") if getattr(self, n) is not None]
        if self.settle:
            given.append("settle = true")
        if len(given) > 1:
            raise ValueError(f"give one of end_time, periods or settle = true, not "
                             f"{' and '.join(given)}")
        if not given:
            raise ValueError("give end_time (s), periods or settle = true")
        if not self.settle:
            for name in ("max_time", "ke_per_particle"):
                if getattr(self, name) is not None:
                    raise ValueError(f"{name} applies only with settle = true")
        return self

    @model_validator(mode="after")
    def _one_cadence_each(self) -> RunSection:
        for interval, per_period in CADENCES.items():
            if getattr(self, per_period) is not None and interval in self.model_fields_set:
                raise ValueError(f"give {interval} (s) or {per_period}, not both")
        return self


class BedSection(_Section):
    """``[bed]``: how an oscillating-flow case's initial bed is made: random insertion
    (``run.seed``), then settling under gravity less buoyancy, DEM only, until at rest."""

    max_time: PositiveFloat = Field(1.0, description="give up settling after this long (s)", le=1e4)
    ke_per_particle: PositiveFloat | None = Field(
        None, description="'at rest' threshold on the mean kinetic energy per particle (J); "
                          "default 1e-6 m g d of the lightest species", le=1.0)
    hold_time: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = Field(
        0.0, description="hold the settled bed in place, at rest, from t = 0 for this long "
                         "(s): a fixed porous bed the liquid spins up over; released after", le=1e4)
    fixed_depth: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = Field(
        0.0, description="fix for the whole run every grain whose centre lies more than this "
                         "far (m) below the settled bed's surface: a rough fixed base the "
                         "bed above cannot slide on; 0: none", le=10.0)
    tiles: Annotated[int, Field(ge=1, le=4096)] = Field(
        1, description="settle the bed in one tiles-th of the pipe (its length, axial cells "
                       "and every species' count divided by tiles) and repeat it that many "
                       "times along the axis: a long pipe's settle at the cost of one tile's")


class ForcesSection(_Section):
    """``[coupling.forces]``: which fluid forces act on the particles (docs/model.md §4)."""

    pressure_gradient: bool = Field(True, description="pressure gradient with the drive and "
                                                      "buoyancy, ρf V_p (F(t) − g) − V_p ∇p")
    drag: bool = Field(True, description="Gidaspow drag (Ergun / Wen–Yu)")
    added_mass: bool = Field(True, description="added mass, C_A = 0.5, implicit")
    saffman: bool = Field(True, description="shear (Saffman) lift")
    magnus: bool = Field(True, description="rotation (Magnus) lift")
    torque: bool = Field(True, description="viscous fluid torque")


class CouplingSection(_Section):
    """``[coupling]``: how particles and liquid exchange (docs/model.md §4)."""

    substeps: Annotated[int, Field(ge=1, le=100_000)] = Field(
        50, description="DEM steps per liquid step, n_sub")
    force_updates: Annotated[int, Field(ge=1, le=100_000)] = Field(
        5, description="fluid-force evaluations per liquid step (must divide substeps)")
    bandwidth: PositiveFloat = Field(6e-3, description="smoothing-kernel bandwidth b (m)", le=1.0)
    turbulence_damping: bool = Field(
        False, description="k-epsilon with the grains' drag on the fluctuations: k and ε "
                           "drained at 2β/(ρf Φ), β Gidaspow's for the mix's Sauter-mean d")
    turbulence_pore_limit: bool = Field(
        False, description="k-epsilon whose eddies do not reach into the bed: the "
                           "turbulence length scale limited to κ d_h/2, d_h the pores' "
                           "hydraulic diameter (2/3) d Φ/(1 − Φ) for the mix's Sauter-mean d")
    turbulent_dispersion: bool = Field(
        False, description="the grains see the k-epsilon liquid's velocity fluctuation "
                           "beside its mean: a random walk of variance 2k/3 per component "
                           "and Lagrangian time dispersion_lifetime k/ε, seeded by run.seed")
    dispersion_lifetime: Annotated[float, Field(gt=0.0, le=10.0, allow_inf_nan=False)] = Field(
        LIFETIME_CONSTANT, description="C_L of the fluctuation's Lagrangian time "
                                       "T_L = C_L k/ε (turbulent_dispersion)")
    dispersion_variances: Annotated[list[Annotated[float, Field(gt=0.0, lt=2.0)]],
                                    Field(min_length=3, max_length=3)] = Field(
        list(ISOTROPIC_VARIANCES), description="the fluctuation's variances σ²/k along x (the "
        "pipe), y (across) and z (up), summing to 2 since k = ½ Σ σ²: isotropic by default; "
        "[1.107, 0.556, 0.337] is Nezu & Nakagawa's wall layer (turbulent_dispersion)")
    implicit_drag: bool = Field(
        False, description="the liquid takes the grains' drag locally (the trilinear "
                           "weights the grains sample it with) and implicitly: damps the "
                           "liquid's node-to-node modes inside a bed")
    min_liquid_fraction: Annotated[float, Field(gt=0.0, lt=1.0, allow_inf_nan=False)] = Field(
        0.3, description="floor Φ_min of the liquid fraction")
    two_way: bool = Field(True, description="false: the liquid does not feel the particles")
    time_coupling: Literal["sequential", "lagged"] | None = Field(
        None, description="sequential: the DEM of a liquid step sees the liquid at that "
        "step's start and end; lagged: at the previous step's end and this one's start, "
        "extrapolated, so the two phases can run at once; default: lagged in the "
        "concurrent layout, sequential otherwise (docs/coupling.md)")
    layout: Literal["colocated", "concurrent", "auto"] = Field(
        "colocated", description="colocated: every rank holds both phases of one axial "
        "block; concurrent: half the ranks hold the particles, half the liquid, advancing "
        "at the same time with the lagged time coupling (an even rank count); auto: "
        "concurrent on an even rank count when time_coupling is lagged and implicit_drag "
        "is off, else colocated (docs/coupling.md)")
    forces: ForcesSection = ForcesSection()

    @model_validator(mode="after")
    def _variances_make_k(self) -> CouplingSection:
        if abs(sum(self.dispersion_variances) - 2.0) > 1e-6:
            raise ValueError(f"dispersion_variances {list(self.dispersion_variances)} sum to "
                             f"{sum(self.dispersion_variances):.6g}; σ²/k along x, y, z must "
                             "sum to 2 (k = ½ Σ σ²)")
        return self

    @model_validator(mode="after")
    def _updates_divide_substeps(self) -> CouplingSection:
        if self.substeps % self.force_updates:
            raise ValueError(f"force_updates ({self.force_updates}) must divide substeps "
                             f"({self.substeps})")
        return self


class LiquidSection(_Section):
    """``[liquid]``: the liquid phase of an oscillating-flow case (docs/model.md §2)."""

    density: PositiveFloat = Field(reference.WATER_DENSITY, description="ρf (kg/m³)", le=30_000.0)
    viscosity: PositiveFloat = Field(reference.WATER_VISCOSITY,
                                     description="kinematic viscosity ν (m²/s)", le=1.0)
    turbulence: Literal["k-epsilon", "laminar"] = Field(
        "k-epsilon", description="k-epsilon (standard, log-law wall functions) or laminar")
    turbulence_intensity: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = Field(
        0.05, description="initial k = 1.5 (I U)² of the liquid at rest (k-epsilon); U the "
                          "larger of U0 and the steady bulk velocity under drive.mean_gradient")
    mixing_length: PositiveFloat | None = Field(
        None, description="initial ε = C_μ^¾ k^1.5 / ℓ (m); default 0.07 pipe diameters", le=10.0)


#: Upper bound of ``drive.mean_gradient`` (m/s²): a mean pressure gradient of the
#: liquid's own hydrostatic one, −dp/dx = ρf g. In the 50 mm pipe that is a wall shear
#: stress ρf G D/4 ≈ 120 Pa, a Shields number of about 6 on a 2 mm grain of specific
#: gravity 2 (sheet flow sets in near 0.8), and from about μ (s − 1) g ≈ 4.9 m/s² the
#: pressure gradient alone pushes a bed of friction 0.5 along the pipe as a plug. A value
#: above it is most likely a gradient in Pa/m given for one in m/s² (ρf ≈ 1000 times more).
MAX_MEAN_GRADIENT = reference.GRAVITY


class DriveSection(_Section):
    """``[drive]``: the axial pressure gradient F(t) = G + U0 ω cos ωt (docs/model.md §5): an
    oscillation (U0 > 0), a steady mean gradient G, or both."""

    u0: NonNegativeFloat = Field(0.15, description="bulk-velocity amplitude U0 of a plug flow "
                                                   "(m/s); 0: no oscillation", le=10.0)
    period: PositiveFloat = Field(0.18, description="oscillation period T (s); unused by a "
                                                    "steady drive (u0 = 0, mean_gradient > 0)",
                                                    le=1e4)
    mean_gradient: Annotated[float, Field(ge=0.0, le=MAX_MEAN_GRADIENT,
                                          allow_inf_nan=False)] = Field(
        0.0, description="steady part G of the body force per unit mass (m/s²), the mean "
                         "pressure gradient −dp/dx / ρf; the flow goes along +x")
    mean_gradient_ramp: list[list[float]] | None = Field(
        None, description="instead of a constant mean_gradient, G(t) piecewise linear "
                          "through [[t (s), G (m/s²)], ...], times increasing; G_0 before "
                          "the first time, the last G after the last")

    @model_validator(mode="after")
    def _one_mean_gradient(self) -> DriveSection:
        ramp = self.mean_gradient_ramp
        if ramp is None:
            return self
        if self.mean_gradient != 0.0:
            raise ValueError("give mean_gradient or mean_gradient_ramp, not both")
        if len(ramp) < 2:
            raise ValueError("mean_gradient_ramp needs two or more [t, G] points")
        for i, point in enumerate(ramp):
            if len(point) != 2 or not all(math.isfinite(v) for v in point):
                raise ValueError(f"mean_gradient_ramp[{i}] = {point}: give [t (s), G (m/s²)], "
                                 "two finite numbers")
            if not 0.0 <= point[0] <= 1e4 or not 0.0 <= point[1] <= MAX_MEAN_GRADIENT:
                raise ValueError(f"mean_gradient_ramp[{i}] = {point}: t must be in [0, 1e4] s "
                                 "(as run.end_time) and G in "
                                 f"[0, {MAX_MEAN_GRADIENT:g}] m/s² (as mean_gradient)")
        for (t0, _), (t1, _) in zip(ramp, ramp[1:], strict=False):
            if not t1 > t0:
                raise ValueError(f"mean_gradient_ramp: its times must increase ({t0:g} s "
                                 f"then {t1:g} s)")
        return self

    @property
    def steady_gradient(self) -> float:
        """G at t = 0 (m/s²): ``mean_gradient``, or the ramp's first value."""
        return self.mean_gradient_ramp[0][1] if self.mean_gradient_ramp else self.mean_gradient

    @property
    def has_period(self) -> bool:
        """True unless the drive is a steady mean gradient alone (u0 = 0, G > 0 or a ramp).

        A liquid at rest (u0 = 0, G = 0) keeps ``period`` as its time unit: it is the
        zero-amplitude member of the oscillating family, so a sweep over U0 from 0
        compares its runs at equal t/T (docs/reference-case.md does).
        """
        return self.u0 > 0.0 or (self.mean_gradient == 0.0 and self.mean_gradient_ramp is None)


class OutputSection(_Section):
    """``[output]``: where the results go."""

    dir: Annotated[str, Field(min_length=1)] | None = Field(
        None, description="output directory, relative to the working directory "
                          "(default: runs/<case.name>)")
    figures: bool = Field(True, description="segsim run draws the figures (figures/*.png) "
                                            "when the run has finished; false for runs "
                                            "whose data alone is wanted (segsim plot draws "
                                            "them later)")


class CaseSpec(_Section):
    """A whole, field-by-field valid case file (cross-field checks: :func:`check_case`)."""

    case: CaseSection
    geometry: GeometrySection = GeometrySection()
    species: Annotated[list[SpeciesSection], Field(min_length=1, max_length=64)]
    contact: ContactSection
    run: RunSection
    liquid: LiquidSection | None = None
    drive: DriveSection | None = None
    coupling: CouplingSection | None = None
    bed: BedSection | None = None
    output: OutputSection = OutputSection()

    @property
    def n_particles(self) -> int:
        return sum(s.count for s in self.species)

    @property
    def coupled(self) -> bool:
        """True for a case with a liquid (kind oscillating-flow)."""
        return self.case.kind == "oscillating-flow"

    @property
    def period(self) -> float | None:
        """The drive period T (s) of a coupled case; None for a DEM case and for a steady
        drive (:attr:`DriveSection.has_period`)."""
        drive = self.drive or DriveSection()
        return drive.period if self.coupled and drive.has_period else None

    @property
    def target_time(self) -> float:
        """The simulated time the run will not exceed (s)."""
        r = self.run
        if r.settle:
            return r.max_time if r.max_time is not None else 2.0
        if r.periods is not None:
            if self.period is None:
                raise ValueError("run.periods: the case has no drive period")
            return r.periods * self.period
        assert r.end_time is not None
        return r.end_time

    def _per_period(self, name: str) -> float | None:
        n = getattr(self.run, CADENCES[name])
        if n is None:
            return None
        if self.period is None:
            raise ValueError(f"run.{CADENCES[name]}: the case has no drive period")
        return self.period / n

    @property
    def snapshot_interval(self) -> float:
        """Time between snapshots (s): T / ``run.snapshots_per_period``, else
        ``run.snapshot_interval``."""
        return self._per_period("snapshot_interval") or self.run.snapshot_interval

    @property
    def checkpoint_interval(self) -> float:
        """Time between checkpoints (s): T / ``run.checkpoints_per_period``, else
        ``run.checkpoint_interval``."""
        return self._per_period("checkpoint_interval") or self.run.checkpoint_interval

    @property
    def metrics_interval(self) -> float:
        """Time between segregation metrics (s): T / ``run.metrics_per_period``, else
        ``run.metrics_interval``, by default T/20, or the snapshot interval for a case
        without a period (a steady drive)."""
        given = self._per_period("metrics_interval") or self.run.metrics_interval
        if given is not None:
            return given
        period = self.period
        return period / 20.0 if period is not None else self.snapshot_interval

    def physics(self) -> dict[str, Any]:
        """The fields that make two runs 'the same case': all but output, ranks, description."""
        data = self.model_dump(mode="json")
        data.pop("output")
        data["run"].pop("ranks")
        data["case"].pop("description")
        return data


# ---------------------------------------------------------------------- cross-field checks
#: MPI ranks of a case that gives no ``run.ranks``, before the cap at the slots there are.
DEFAULT_RANKS = 2


def default_ranks(slots: int | None = None) -> int:
    """The rank count of a case that gives no ``run.ranks``: :data:`DEFAULT_RANKS`, capped
    at ``slots``, the MPI slots there are (default: this machine's core count, which is
    also what a local cluster's worker offers). ``segsim run``, sweeps and the service all
    take it, so that a case gives one result whichever way it is run."""
    slots = slots if slots is not None else (os.cpu_count() or 1)
    return max(1, min(DEFAULT_RANKS, slots))


def case_ranks(spec: CaseSpec, ranks: int | None = None, default: int | None = None) -> int:
    """The rank count a case runs on, by the one rule every entry point follows.

    ``ranks``: an override (``--ranks``, ``sweep.ranks``) if given; else the case's
    ``run.ranks``; else ``default`` (the service's ``SEGSIM_RANKS``) if given; else
    :func:`default_ranks`.
    """
    if ranks is not None:
        return ranks
    return spec.run.ranks or default or default_ranks()


def case_layout(spec: CaseSpec, ranks: int) -> str:
    """Where the phases run on ``ranks`` ranks: "colocated" or "concurrent".

    ``coupling.layout``, with "auto" resolved: concurrent on an even rank count when the
    time coupling is lagged (each particle rank then runs beside its liquid partner, and
    1 + 1 ranks give the serial lagged run bit for bit) and nothing needs the co-located
    layout (``implicit_drag``), co-located otherwise.
    """
    c = spec.coupling
    if c is None:
        return "colocated"
    if c.layout == "auto":
        side_by_side = c.time_coupling == "lagged" and not c.implicit_drag
        return "concurrent" if side_by_side and ranks % 2 == 0 else "colocated"
    return c.layout


def case_time_coupling(spec: CaseSpec, ranks: int) -> str:
    """The time coupling a case runs with on ``ranks`` ranks: ``coupling.time_coupling``,
    or when not given the layout's (lagged in the concurrent layout, which needs it,
    sequential otherwise)."""
    c = spec.coupling
    if c is not None and c.time_coupling is not None:
        return c.time_coupling
    return "lagged" if case_layout(spec, ranks) == "concurrent" else "sequential"


def contact_range(spec: CaseSpec) -> float:
    """Largest diameter plus the default Verlet skin (m): the ghost layer width per side.

    DemSystem's own rule, so that a decomposition it would refuse is refused here, before
    anything is written.
    """
    from solver.dem.particles import contact_range as dem_contact_range

    return dem_contact_range([s.diameter for s in spec.species])


#: The liquid's axial ghost layers on each side of a rank's block (the local-cubic departure
#: stencil's reach): :meth:`solver.model.Model.coupled`'s ``halo`` (a test holds them equal).
LIQUID_HALO = 3


def tile_of(spec: CaseSpec) -> CaseSpec:
    """The case of one of ``bed.tiles`` tiles: its pipe length, axial cells and every
    species' count divided by the tiles, one tile (:func:`solver.cases.beds.settle_bed`)."""
    tiles = spec.bed.tiles if spec.bed is not None else 1
    data = spec.model_dump(exclude_unset=True)   # the case as given, for validation again
    data.setdefault("geometry", {})
    data["geometry"]["pipe_length"] = spec.geometry.pipe_length / tiles
    data["geometry"]["n_axial"] = spec.geometry.n_axial // tiles
    for s in data["species"]:
        s["count"] //= tiles
    data["bed"]["tiles"] = 1
    return CaseSpec.model_validate(data)


def _tile_problems(spec: CaseSpec) -> list[tuple[str, str]]:
    """A ``bed.tiles`` that does not divide the counts and axial cells into tiles a DEM
    box can hold."""
    tiles = spec.bed.tiles if spec.bed is not None else 1
    if tiles == 1:
        return []
    rest = [f"{s.name} {s.count}" for s in spec.species if s.count % tiles]
    if rest:
        return [("bed.tiles", f"{tiles} tiles do not divide every species' count "
                              f"({', '.join(rest)})")]
    cells = spec.geometry.n_axial
    if cells % tiles or cells // tiles < 4:
        return [("bed.tiles", f"{tiles} tiles do not divide geometry.n_axial ({cells}) into "
                              "tiles of at least 4 axial cells")]
    tile_length = spec.geometry.pipe_length / tiles
    if tile_length < 2.0 * contact_range(spec):
        return [("bed.tiles", f"a tile {tile_length:.4g} m long is less than twice the contact "
                              f"range ({2.0 * contact_range(spec):.4g} m): fewer tiles")]
    return []


def check_case(spec: CaseSpec, ranks: int | None = None) -> list[tuple[str, str]]:
    """Problems that involve more than one field, as (dotted path, message) pairs."""
    problems: list[tuple[str, str]] = []
    names = [s.name for s in spec.species]
    for i, name in enumerate(names):
        if name in names[:i]:
            problems.append((f"species[{i}].name", f"duplicate species name {name!r}"))
    radius = 0.5 * spec.geometry.pipe_diameter
    for i, s in enumerate(spec.species):
        if s.diameter >= spec.geometry.pipe_diameter:
            problems.append((f"species[{i}].diameter",
                             f"{s.diameter:g} m is not smaller than the pipe diameter "
                             f"{spec.geometry.pipe_diameter:g} m"))
    if problems:   # what follows (packing, slabs) would only restate a grain that cannot fit
        return problems
    if spec.n_particles == 0:
        problems.append(("species", "every count is 0: there is nothing to simulate"))
    v_solid = sum(s.count * math.pi / 6.0 * s.diameter**3 for s in spec.species)
    v_pipe = math.pi * radius**2 * spec.geometry.pipe_length
    if v_solid > RANDOM_PACKING_LIMIT * v_pipe:
        problems.append(("species",
                         f"the {spec.n_particles} particles fill {v_solid / v_pipe:.0%} of the "
                         f"pipe volume; no random packing exceeds "
                         f"{RANDOM_PACKING_LIMIT:.0%}: lower the counts or enlarge the pipe"))
    problems += _tile_problems(spec)
    n = case_ranks(spec, ranks)
    where = "run.ranks" if ranks is None else "--ranks"
    concurrent = case_layout(spec, n) == "concurrent"
    if concurrent and n % 2:
        problems.append((where, f"{n} rank(s): the concurrent layout (coupling.layout) pairs "
                                "one particle rank with one liquid rank: give an even "
                                "number"))
    # The axis is periodic, so even one rank needs a slab twice the contact range wide
    # (its ghosts are images of itself across the seam). In the concurrent layout half the
    # ranks hold the particles.
    n_dem = max(1, n // 2) if concurrent else n
    width = spec.geometry.pipe_length / n_dem
    need = 2.0 * contact_range(spec)
    if width < need:
        fit = int(spec.geometry.pipe_length // need) * (2 if concurrent else 1)
        advice = f"use at most {fit} rank(s)" if fit >= 1 else "use a longer pipe"
        who = f"{n_dem} particle rank(s)" if concurrent else f"{n} rank(s)"
        problems.append((where, f"{who} cut the {spec.geometry.pipe_length:g} m pipe "
                                f"into slabs {width:.4g} m wide, less than twice the contact "
                                f"range ({need:.4g} m): {advice}"))
    n_liquid = max(1, n // 2) if concurrent else n
    thinnest = spec.geometry.n_axial // n_liquid
    if spec.coupled and n_liquid > 1 and thinnest < LIQUID_HALO:
        # refused here, not when the liquid's exchanger is built after the bed's settle
        fit = max(1, spec.geometry.n_axial // LIQUID_HALO) * (2 if concurrent else 1)
        problems.append((where, f"{n} rank(s) cut the liquid's {spec.geometry.n_axial} "
                                f"axial cells into blocks of {thinnest}, fewer than its "
                                f"halo of {LIQUID_HALO} layers: use at most {fit} rank(s), "
                                "or more geometry.n_axial"))
    if spec.coupling is not None and (spec.liquid or LiquidSection()).turbulence != "k-epsilon":
        for field, why in (("turbulent_dispersion", "the fluctuation's variance and time come "
                                                    "from k and ε"),
                           ("turbulence_pore_limit", "it limits k-epsilon's length scale")):
            if getattr(spec.coupling, field):
                problems.append((f"coupling.{field}", "needs a turbulent liquid "
                                 f"(liquid.turbulence = \"k-epsilon\"): {why}"))
    if (spec.coupling is not None and spec.coupling.layout == "concurrent"
            and spec.coupling.time_coupling == "sequential"):
        problems.append(("coupling.time_coupling", "\"sequential\" cannot run in the "
                         "concurrent layout: its phases run at once only with the lagged "
                         "time coupling (give \"lagged\", or coupling.layout = "
                         "\"colocated\")"))
    held = spec.bed is not None and spec.bed.hold_time > 0.0
    if (held and case_time_coupling(spec, n) == "lagged"
            and (spec.coupling is None or spec.coupling.forces.added_mass)):
        # measured: the bedload case's held bed blew up at t = 0.18 s (docs/coupling.md)
        problems.append(("coupling.time_coupling", "\"lagged\" with a held bed "
                         "(bed.hold_time) is unstable: the held grains hand the liquid "
                         "the added-mass reaction to its own acceleration one liquid step "
                         "late; use \"sequential\" (and coupling.layout = "
                         "\"colocated\")"))
    if spec.coupling is not None and spec.coupling.implicit_drag and concurrent:
        problems.append(("coupling.implicit_drag", "needs coupling.layout = \"colocated\": "
                         "the concurrent layout passes the liquid the reaction alone"))
    if spec.case.kind == "dem-settling":
        for name in ("liquid", "drive", "coupling", "bed"):
            if getattr(spec, name) is not None:
                problems.append((name, "applies to cases with a liquid; a dem-settling case "
                                       "has none"))
        for name in ("periods", "metrics_interval", *CADENCES.values()):
            if getattr(spec.run, name) is not None:
                problems.append((f"run.{name}", "applies to oscillating-flow cases only"))
    elif spec.run.settle:
        problems.append(("run.settle", "an oscillating-flow case settles its bed before "
                                       "t = 0 ([bed]); give run.periods or run.end_time"))
    elif spec.run.periods is not None and spec.period is None:
        drive = spec.drive or DriveSection()
        g = (f"drive.mean_gradient_ramp from {drive.steady_gradient:g} m/s²"
             if drive.mean_gradient_ramp else f"drive.mean_gradient = {drive.mean_gradient:g} m/s²")
        problems.append(("run.periods", f"the drive is steady (drive.u0 = 0, "
                                        f"{g}): it has no "
                                        "period to count; give run.end_time (s)"))
    if spec.coupled and spec.period is None:
        for interval, per_period in CADENCES.items():
            if getattr(spec.run, per_period) is not None:
                problems.append((f"run.{per_period}", f"the drive is steady: it has no "
                                 f"period; give run.{interval} in s instead (--set "
                                 f"run.{interval}=... replaces it)"))
    if spec.run.dt is not None and not problems and spec.run.dt > spec.snapshot_interval:
        problems.append(("run.dt", f"{spec.run.dt:g} s is longer than snapshot_interval "
                                   f"{spec.snapshot_interval:g} s"))
    if not problems:   # first: the fit's arithmetic needs a case within reason
        problems += check_bounds(spec)
    if spec.coupled and not problems:
        problem = fit_problem(spec)
        if problem is not None:
            problems.append(problem)
    return problems


#: What a case may cost before it is refused as beyond reason (:func:`check_bounds`): DEM
#: steps (the reference case takes 4.3e5, its 5.6 periods and the bed's settle), memory
#: (bytes, all ranks together) and snapshot output (bytes).
MAX_DEM_STEPS = 1e9
MAX_MEMORY_BYTES = 64e9
MAX_OUTPUT_BYTES = 1e12
#: The estimates' constants, rounded up from what a run holds: a grain's fields in the DEM
#: (solver.dem.particles.FIELDS, 1.6 kB), its Verlet list and the insertion's 200 tries of
#: it (4.8 kB); a grid cell of the liquid, with the sparse LU factors of its section
#: (measured 4.5-5.5 kB at 32-48 cells across); the process before any of it; a grain and
#: a cell in one snapshot (measured 92 B and 140 B in the reference case's files).
_GRAIN_BYTES, _CELL_BYTES, _BASE_BYTES = 8e3, 6e3, 0.3e9
_SNAPSHOT_GRAIN_BYTES, _SNAPSHOT_CELL_BYTES = 100.0, 150.0


def check_bounds(spec: CaseSpec) -> list[tuple[str, str]]:
    """A case whose estimated DEM step count, memory or snapshot output is beyond reason
    (``MAX_DEM_STEPS``, ``MAX_MEMORY_BYTES``, ``MAX_OUTPUT_BYTES``), as (field, message)
    pairs that say the estimate.

    The DEM step is the solver's default, t_c/20 of the stiffest pair (two of the lightest
    grains, or one of them on the wall; ``solver.dem.contact.default_time_step``), unless
    ``run.dt`` sets it; the simulated time is the run's and, for an oscillating-flow case,
    its bed's settle (``bed.max_time``). Everything here is Python floats of fields pydantic
    has bounded above, so that nothing overflows (a product may reach inf, which is then
    refused); a tiny grain's mass may underflow to 0, which makes the step 0 and the count
    infinite. A refusal names the field that moved furthest from the reference case's, by
    its share of the estimate's logarithm. Called by :func:`check_case` once its other
    checks pass (the run's length needs a valid stop criterion).
    """
    from solver.dem.contact import damping_ratio

    problems: list[tuple[str, str]] = []
    r, c = spec.run, spec.contact
    lightest = min(range(len(spec.species)),
                   key=lambda i: spec.species[i].density * spec.species[i].diameter ** 3)
    g = spec.species[lightest]
    mass = g.density * math.pi / 6.0 * g.diameter * g.diameter * g.diameter
    e_wall = c.restitution_wall if c.restitution_wall is not None else c.restitution
    t_c = min(math.pi * math.sqrt(m_eff / c.k_n) / math.sqrt(1.0 - damping_ratio(e) ** 2)
              for m_eff, e in ((0.5 * mass, c.restitution), (mass, e_wall)))
    dt = r.dt if r.dt is not None else t_c / 20.0
    bed_time = (spec.bed or BedSection()).max_time if spec.coupled else 0.0
    run_time = spec.target_time
    steps = (bed_time + run_time) / dt if dt > 0.0 else math.inf
    stop = ("run.periods" if r.periods is not None else "run.end_time" if r.end_time is not None
            else "run.max_time")
    if steps > MAX_DEM_STEPS:
        how = ("run.dt" if r.dt is not None else
               f"t_c/20 of two {g.name} grains ({g.diameter:.3g} m, {mass:.3g} kg) at "
               f"contact.k_n = {c.k_n:g} N/m")
        when = (f"{run_time:.4g} s of run after {bed_time:.4g} s of bed settle"
                if spec.coupled else f"{run_time:.4g} s")
        # the reference case's: k_n 5000 N/m, 2 mm grains, a step of 4.65 µs, 2.0 s
        time_field = "bed.max_time" if bed_time > run_time else stop
        step = {"run.dt": math.log(4.65e-6 / dt)} if r.dt is not None else {
            "contact.k_n": 0.5 * math.log(c.k_n / 5000.0),
            f"species[{lightest}].diameter": 1.5 * math.log(0.002 / g.diameter),
            f"species[{lightest}].density": 0.5 * math.log(reference.GRAIN_DENSITY / g.density)}
        logs = {**step, time_field: math.log((bed_time + run_time) / 2.0)}
        field = max(logs, key=logs.__getitem__)
        problems.append((field, f"about {steps:.3g} DEM steps, a step of {dt:.3g} s ({how}) "
                                f"over {when}: beyond the {MAX_DEM_STEPS:.0e} a case may take; "
                                "a softer contact, heavier grains or a shorter run need fewer"))
    n = spec.n_particles
    cells = spec.geometry.n_cross * spec.geometry.n_cross * spec.geometry.n_axial
    smallest = min(range(len(spec.species)), key=lambda i: spec.species[i].diameter)
    d_min = spec.species[smallest].diameter
    d_max = max(s.diameter for s in spec.species)
    pipe = spec.geometry.pipe_diameter
    # the insertion's bins, 2 r_max wide, each with room for 0.7405 of its volume in the
    # smallest grains and 6 more (solver.dem.insertion), 8 bytes a slot
    v_min = math.pi / 6.0 * d_min * d_min * d_min
    v_max = d_max * d_max * d_max
    # a diameter so small that its cube underflows needs more bins than any memory holds
    insertion = (spec.geometry.pipe_length * pipe * pipe / v_max
                 * (0.7405 * v_max / v_min + 7.0) * 8.0
                 if v_min > 0.0 and v_max > 0.0 else math.inf)
    parts = {"species": n * _GRAIN_BYTES, "geometry": insertion,
             "geometry.n_axial": cells * _CELL_BYTES if spec.coupled else 0.0}
    memory = _BASE_BYTES + sum(parts.values())
    if memory > MAX_MEMORY_BYTES:
        field = max(parts, key=parts.__getitem__)
        if field == "geometry":   # the pipe's volume over the smallest grain's
            logs = {"geometry.pipe_length": math.log(spec.geometry.pipe_length
                                                     / reference.PIPE_LENGTH),
                    "geometry.pipe_diameter": 2.0 * math.log(pipe / reference.PIPE_DIAMETER),
                    f"species[{smallest}].diameter": 3.0 * math.log(0.002 / d_min)}
            field = max(logs, key=logs.__getitem__)
        problems.append((field, f"about {memory / 1e9:.3g} GB of memory ({n} grains "
                                f"{parts['species'] / 1e9:.3g} GB, their insertion into the "
                                f"pipe {insertion / 1e9:.3g} GB, {cells} grid cells "
                                f"{parts['geometry.n_axial'] / 1e9:.3g} GB): beyond the "
                                f"{MAX_MEMORY_BYTES / 1e9:.0f} GB a case may take"))
    snapshots = min(run_time / spec.snapshot_interval, steps) + 1.0
    output = snapshots * (n * _SNAPSHOT_GRAIN_BYTES
                          + (cells * _SNAPSHOT_CELL_BYTES if spec.coupled else 0.0))
    if output > MAX_OUTPUT_BYTES:
        field = ("run.snapshots_per_period" if r.snapshots_per_period is not None
                 else "run.snapshot_interval")
        problems.append((field, f"about {snapshots:.3g} snapshots of {n} grains"
                                f"{f' and {cells} cells' if spec.coupled else ''}, "
                                f"{output / 1e9:.3g} GB: beyond the "
                                f"{MAX_OUTPUT_BYTES / 1e9:.0f} GB a case may write"))
    return problems


# ---------------------------------------------------------------------- units
def _inner_model(annotation: Any) -> type[BaseModel] | None:
    """The pydantic model inside a field's annotation (list[X], X | None, Annotated)."""
    stack = [annotation]
    while stack:
        t = stack.pop()
        if isinstance(t, type) and issubclass(t, BaseModel):
            return t
        stack.extend(getattr(t, "__args__", ()))
        origin = getattr(t, "__origin__", None)
        if origin is not None:
            stack.append(origin)
    return None


#: The unit symbols a field description may give in parentheses, "(kg/m³)", "(m²/s)".
_UNIT = re.compile(r"\(((?:kg|m|s|N|J|Pa|K|W|Hz|rad)[²³]?(?:[/·](?:kg|m|s|N|J|Pa|K|W|Hz|rad)"
                   r"[²³]?)*)\)")


def _field_units() -> dict[str, str]:
    """Every numeric case field by dotted name (``species[*].density`` for the entries of
    an array of tables), with its units: the first SI unit its description gives in
    parentheses, else "1" (a number without units: a count, a ratio, t/T)."""
    table: dict[str, str] = {}

    def walk(model: type[BaseModel], prefix: str) -> None:
        for name, info in model.model_fields.items():
            inner = _inner_model(info.annotation)
            kind = str(info.annotation)
            if inner is not None:
                walk(inner, f"{prefix}{name}{'[*]' if 'list' in kind else ''}.")
            elif re.search(r"\b(float|int)\b", kind) and "list" not in kind:
                m = _UNIT.search(info.description or "")
                table[f"{prefix}{name}"] = m.group(1) if m else "1"

    walk(CaseSpec, "")
    return table


#: The units of every case field (:func:`field_units`), from this schema's descriptions.
FIELD_UNITS = _field_units()


def field_units(field: str) -> str | None:
    """The units of the case field ``field`` by its dotted name (``drive.u0`` -> "m/s",
    ``species[1].density`` or ``species[*].density`` -> "kg/m³", ``contact.friction`` ->
    "1"); None for a name that is no case field."""
    return FIELD_UNITS.get(re.sub(r"\[(\d+|\*)\]", "[*]", field))


# ---------------------------------------------------------------------- time steps
#: A time within this fraction of a step of a whole number of steps counts as one.
STEP_TOLERANCE = 1e-9
#: The liquid step is shortened to fit the output times by at most this factor; a case
#: whose output times need more (no common step of at least half the natural one) is an
#: error naming the field.
MIN_FIT = 0.5


def output_times(spec: CaseSpec) -> list[tuple[str, float]]:
    """An oscillating-flow case's output intervals and end time (s), each with the field
    that sets it as the case spells it (``run.metrics_per_period`` or
    ``run.metrics_interval``, ...; ``run.periods`` or ``run.end_time``): the times the
    liquid step must land on."""
    r = spec.run

    def spelt(interval: str) -> str:
        per_period = CADENCES[interval]
        return f"run.{per_period}" if getattr(r, per_period) is not None else f"run.{interval}"

    return [(spelt("metrics_interval"), spec.metrics_interval),
            (spelt("snapshot_interval"), spec.snapshot_interval),
            (spelt("checkpoint_interval"), spec.checkpoint_interval),
            ("run.periods" if r.periods is not None else "run.end_time", spec.target_time)]


def _exact(t: float) -> Fraction:
    # a time as the fraction it was meant as: 0.18 / 20 -> 9/1000, 5.6 * 0.18 -> 126/125
    return Fraction(t).limit_denominator(10**9)


def common_step(times: Sequence[float]) -> float:
    """The longest time (s) of which each of ``times`` (s) is a whole multiple: their
    greatest common divisor, each time read as the nearest fraction of denominator at most
    1e9 (so that the round-off of 0.18/20 does not count)."""
    g = Fraction(0)
    for t in map(_exact, times):
        g = Fraction(math.gcd(g.numerator * t.denominator, t.numerator * g.denominator),
                     g.denominator * t.denominator)
    return float(g)


def _whole(t: float, step: float) -> bool:
    k = t / step
    return abs(k - round(k)) <= STEP_TOLERANCE * max(1.0, k)


def fitted_step(step: float, times: Sequence[float]) -> float:
    """The liquid step (s) a run takes: ``step`` itself (bit for bit) if each of ``times``
    (s) is a whole number of it already, else the longest step below it of which each is,
    :func:`common_step` / n with n = ⌈common step / ``step``⌉ — never longer than
    ``step``, so no stability limit it keeps is crossed."""
    if all(_whole(t, step) for t in times):
        return step
    base = common_step(times)
    return base / math.ceil(base / step * (1.0 - STEP_TOLERANCE))


def contact_steps(spec: CaseSpec) -> tuple[float, float | None]:
    """(DEM step, liquid step) in s before they are fitted to the outputs: ``run.dt`` or
    the contact law's t_c/20 of the stiffest pair (it follows the grains' masses), and
    ``coupling.substeps`` of it for a coupled case (None without a liquid). The settled
    bed is made with this DEM step."""
    from solver.dem.contact import default_time_step, pair_tables

    dem = spec.run.dt or default_time_step(pair_tables(to_species(spec), to_contact(spec)))
    if not spec.coupled:
        return dem, None
    return dem, substeps_of(spec) * dem


def substeps_of(spec: CaseSpec) -> int:
    """DEM steps per liquid step of a coupled case (``coupling.substeps``)."""
    return spec.coupling.substeps if spec.coupling is not None else CouplingSection().substeps


def fit_problem(spec: CaseSpec) -> tuple[str, str] | None:
    """Why the liquid step of a coupled case cannot land on each of its output times and
    its end: (the field, the message) of the first time that leaves the times no common
    step of at least :data:`MIN_FIT` of the natural liquid step; None if it can."""
    if not spec.coupled:
        return None
    _, liquid = contact_steps(spec)
    times: list[float] = []
    for name, t in output_times(spec):
        if common_step([*times, t]) >= MIN_FIT * liquid * (1.0 - STEP_TOLERANCE):
            times.append(t)
            continue
        if not times:
            return name, (f"{t:g} s is shorter than half the liquid step "
                          f"({1e3 * liquid:.4g} ms), which cannot land on each of its "
                          f"times; give at least {MIN_FIT * liquid:.3g} s, or a shorter "
                          "liquid step (coupling.substeps)")
        share = common_step(times)
        near = max(share, round(t / share) * share)
        given, suggest = f"{t:g} s", f"a multiple of {share:g} s (e.g. {near:g} s)"
        if name == "run.periods":
            given = f"{spec.run.periods:g} periods ({t:g} s)"
            suggest = f"a multiple of {share / spec.period:g} periods (e.g. " \
                      f"{near / spec.period:g})"
        return name, (f"{given} is not a whole multiple of {share:g} s, the step the output "
                      "times before it share, nor of a step at least half the liquid step "
                      f"({1e3 * liquid:.4g} ms): the liquid steps could not land on every "
                      f"output time and on the end; give {suggest}")
    return None


# ---------------------------------------------------------------------- messages
def _model_at(loc: tuple[int | str, ...]) -> type[BaseModel] | None:
    """The pydantic model that holds the field at ``loc`` (for 'allowed fields' hints)."""
    model: type[BaseModel] | None = CaseSpec
    for part in loc[:-1]:
        if isinstance(part, int) or model is None:
            continue
        field = model.model_fields.get(part)
        if field is None:
            return None
        model = _inner_model(field.annotation)
    return model


def dotted(loc: tuple[int | str, ...]) -> str:
    """('species', 1, 'diameter') -> 'species[1].diameter'."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _describe(err: dict[str, Any]) -> str:
    kind, ctx, value = err["type"], err.get("ctx") or {}, err.get("input")
    got = f" (got {value!r})"
    if kind == "greater_than":
        return f"must be > {ctx['gt']:g}{got}"
    if kind == "greater_than_equal":
        return f"must be >= {ctx['ge']:g}{got}"
    if kind == "less_than_equal":
        return f"must be <= {ctx['le']:g}{got}"
    if kind == "less_than":
        return f"must be < {ctx['lt']:g}{got}"
    if kind == "finite_number":
        return f"must be a finite number{got}"
    if kind in ("float_type", "float_parsing"):
        return f"must be a number{got}"
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return f"must be an integer{got}"
    if kind in ("bool_type", "bool_parsing"):
        return f"must be true or false{got}"
    if kind == "string_type":
        return f"must be a string{got}"
    if kind == "string_pattern_mismatch":
        return f"must be letters, digits, '_', '-' or '.', starting with a letter or digit{got}"
    if kind == "literal_error":
        return f"must be {ctx.get('expected')}{got}"
    if kind == "missing":
        return "required field is missing"
    if kind in ("model_type", "model_attributes_type", "dict_type"):
        return f"must be a table{got}"
    if kind == "list_type":
        return f"must be an array of tables ([[...]]){got}"
    if kind == "too_short":
        return f"needs at least {ctx.get('min_length')} entr(y/ies)"
    if kind == "extra_forbidden":
        removed = REMOVED_FIELDS.get(tuple(p for p in err["loc"] if isinstance(p, str)))
        if removed is not None:
            return removed
        model = _model_at(err["loc"])
        allowed = sorted(model.model_fields) if model is not None else []
        name = str(err["loc"][-1])
        close = difflib.get_close_matches(name, allowed, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        return f"unknown field{hint} (allowed: {', '.join(allowed)})"
    if kind == "value_error":
        return str(ctx.get("error", err["msg"]))
    return err["msg"]


def format_errors(source: str, problems: list[tuple[str, str]]) -> str:
    """One message listing every problem, each on a line starting with the file name."""
    return "\n".join(f"{source}: {path}: {msg}" for path, msg in problems)


def _problems(exc: ValidationError) -> list[tuple[str, str]]:
    return [(dotted(tuple(e["loc"])), _describe(e)) for e in exc.errors()]


# ---------------------------------------------------------------------- loading
def parse_case(data: dict[str, Any], source: str = "<case>", ranks: int | None = None
               ) -> CaseSpec:
    """Validate an already-parsed case (a dict as TOML gives it).

    Parameters
    ----------
    data : the case as nested dicts and lists
    source : file name used in error messages
    ranks : a rank count that overrides ``run.ranks`` (the ``--ranks`` option), checked too

    Raises
    ------
    CaseError
        naming ``source`` and the dotted path of every offending field.
    """
    try:
        spec = CaseSpec.model_validate(data)
    except ValidationError as exc:
        problems = _problems(exc)
        raise CaseError(format_errors(source, problems), problems) from None
    if ranks is not None and ranks < 1:
        raise CaseError(f"{source}: --ranks: must be >= 1 (got {ranks})",
                        [("--ranks", f"must be >= 1 (got {ranks})")])
    problems = check_case(spec, ranks)
    if problems:
        raise CaseError(format_errors(source, problems), problems)
    return spec


_INDEX = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")
#: ``name[*].field``: ``field`` of every entry of the array of tables ``name``.
_EVERY = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\[\*\]\.(.+)$")


def expand_every(data: dict[str, Any], key: str, value: Any, where: str) -> dict[str, Any]:
    """The plain overrides ``key = value`` stands for on the case ``data``:
    ``species[*].density`` sets ``species[0].density``, ``species[1].density``, ... ; any
    other key stands for itself. The one expansion of ``[*]``, shared by ``--set`` and the
    sweep files' axes. ``where``: how a message names the key (``case.toml: --set KEY``).

    Raises
    ------
    CaseError
        for a ``*`` anywhere but in ``name[*].field``, or an array of tables the case
        does not have.
    """
    m = _EVERY.match(key)
    if m is None:
        if "*" in key:
            raise CaseError(f"{where}: '*' is allowed only as name[*].field, e.g. "
                            "species[*].density")
        return {key: value}
    name, rest = m.groups()
    entries = data.get(name)
    if not isinstance(entries, list) or not entries:
        raise CaseError(f"{where}: the case has no {name} entries")
    return {f"{name}[{i}].{rest}": value for i in range(len(entries))}


def apply_overrides(data: dict[str, Any], overrides: dict[str, Any], source: str = "<case>"
                    ) -> dict[str, Any]:
    """A copy of the parsed case ``data`` with ``overrides`` set by dotted name.

    Keys like ``drive.u0``, ``run.periods``, ``species[1].count``: each part a table (made
    if missing) or, with ``[i]``, an entry of an array of tables; ``species[*].density``
    sets the field of every entry. The value replaces
    whatever was there; validation (:func:`parse_case`) then judges it like the file's own.
    None removes the field, which then takes its default (TOML has no null): e.g.
    ``run.periods = None`` with ``run.end_time = 1.0`` turns a run counted in periods into
    one of a given time, as a steady drive needs.

    Raises
    ------
    CaseError
        naming ``source`` and the key, for a malformed key or an index out of range.
    """
    import copy

    out = copy.deepcopy(data)
    plain: dict[str, Any] = {}
    for key, value in overrides.items():
        plain.update(expand_every(out, key, value, f"{source}: --set {key}"))
    for key, value in plain.items():
        parts = key.split(".")
        node: Any = out
        for depth, part in enumerate(parts):
            m = _INDEX.match(part)
            if m is None:
                raise CaseError(f"{source}: --set {key}: {part!r} is not a field name "
                                "(fields are dotted names, e.g. drive.u0 or species[1].count)")
            name, index = m.group(1), m.group(2)
            last = depth == len(parts) - 1
            if not isinstance(node, dict):
                raise CaseError(f"{source}: --set {key}: {'.'.join(parts[:depth])} is not a "
                                "table")
            if index is None:
                if last and value is None:
                    node.pop(name, None)
                elif last:
                    node[name] = value
                else:
                    node = node.setdefault(name, {})
                continue
            entries = node.get(name)
            i = int(index)
            if not isinstance(entries, list) or i >= len(entries):
                have = len(entries) if isinstance(entries, list) else 0
                raise CaseError(f"{source}: --set {key}: {name} has {have} entr(y/ies), no "
                                f"[{i}]")
            if last:
                entries[i] = value
            else:
                node = entries[i]
    for interval, per_period in CADENCES.items():     # one field, two spellings
        if f"run.{interval}" in plain and f"run.{per_period}" in plain:
            raise CaseError(f"{source}: --set run.{interval} and run.{per_period}: give one "
                            "(the same cadence in s or per period)")
        for given, other in ((f"run.{interval}", per_period), (f"run.{per_period}", interval)):
            if given in plain and isinstance(out.get("run"), dict):
                out["run"].pop(other, None)
    _mark_description(out, plain)
    return out


#: How a description says which fields were changed after it was written.
_CHANGED = re.compile(r"^(.*?) \[changed since: (.*)\]$", re.S)


def _mark_description(data: dict[str, Any], overrides: dict[str, Any]) -> None:
    """Say in ``case.description`` (if there is one, and the overrides did not set it)
    which fields were set after it was written: its text describes the case as it was
    (the shipped reference case's names its amplitude and period), and it is copied into
    every output file."""
    changed = {k: v for k, v in overrides.items() if not k.startswith("case.")}
    case = data.get("case")
    if not changed or not isinstance(case, dict) or "case.description" in overrides:
        return
    text = case.get("description")
    if not isinstance(text, str) or not text:
        return
    m = _CHANGED.match(text)
    base, before = (m.group(1), m.group(2) + "; ") if m else (text, "")
    now = "; ".join(f"{k} = {v!r}" for k, v in changed.items())
    case["description"] = f"{base} [changed since: {before}{now}]"


def dump_toml(data: dict[str, Any]) -> str:
    """A case (nested dicts of scalars, arrays of tables) as TOML text.

    Enough for case files: tables, arrays of tables, strings, booleans, integers, floats
    and arrays of those; what :func:`tomllib.loads` reads back to ``data``.
    """
    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int | float):
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v, ensure_ascii=False)
        if isinstance(v, list | tuple):
            return "[" + ", ".join(value(x) for x in v) + "]"
        raise TypeError(f"cannot write {v!r} to TOML")

    def tables(prefix: str, table: dict[str, Any], lines: list[str], header: str) -> None:
        plain = {k: v for k, v in table.items()
                 if not isinstance(v, dict) and not _table_list(v)}
        if header:
            lines.append(header)
        lines.extend(f"{k} = {value(v)}" for k, v in plain.items())
        if header or plain:
            lines.append("")
        for k, v in table.items():
            name = f"{prefix}{k}"
            if isinstance(v, dict):
                tables(f"{name}.", v, lines, f"[{name}]")
            elif _table_list(v):
                for entry in v:
                    tables(f"{name}.", entry, lines, f"[[{name}]]")

    lines: list[str] = []
    tables("", data, lines, "")
    return "\n".join(lines)


def _table_list(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def read_toml(path: str | os.PathLike[str], what: str = "case file"
              ) -> tuple[dict[str, Any], str]:
    """A TOML file (a case file, a sweep file) parsed, and its text.

    Raises CaseError naming the file: missing, unreadable, or invalid TOML (with the line
    and column).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CaseError(f"{p}: no such {what}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CaseError(f"{p}: cannot read the {what}: {exc}") from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{p}: invalid TOML: {exc}") from None


def read_case_data(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The case file parsed as TOML (not yet validated). Raises CaseError naming it."""
    return read_toml(path)[0]


def load_case(path: str | os.PathLike[str], ranks: int | None = None) -> CaseSpec:
    """Read and validate a TOML case file.

    Parameters
    ----------
    path : the ``CASE.toml`` file
    ranks : optional override of ``run.ranks``, validated against the geometry

    Raises
    ------
    CaseError
        for a missing or unreadable file, TOML syntax errors (with line and column) and
        every schema violation (with the dotted field path).
    """
    return parse_case(read_case_data(path), str(Path(path)), ranks)


# ---------------------------------------------------------------------- to the solver
def to_species(spec: CaseSpec) -> list[Species]:
    """The solver's :class:`~solver.dem.contact.Species`, in case-file order."""
    # Imported here so that validating a case does not pay for numba's import.
    from solver.dem.contact import Species

    return [Species(diameter=s.diameter, density=s.density, name=s.name) for s in spec.species]


def to_contact(spec: CaseSpec) -> ContactModel:
    """The solver's :class:`~solver.dem.contact.ContactModel`."""
    from solver.dem.contact import ContactModel

    c = spec.contact
    return ContactModel(k_n=c.k_n, k_t_ratio=c.k_t_ratio, restitution=c.restitution,
                        restitution_wall=c.restitution_wall, friction=c.friction,
                        friction_wall=c.friction_wall)


def sauter_diameter(spec: CaseSpec) -> float:
    """The mix's Sauter-mean diameter d32 = Σ n d³ / Σ n d² (m): the one of equal
    volume-to-surface ratio, which sets a mixed bed's drag."""
    n3 = sum(s.count * s.diameter**3 for s in spec.species)
    n2 = sum(s.count * s.diameter**2 for s in spec.species)
    return n3 / n2 if n2 > 0 else spec.species[0].diameter


def to_coupling(spec: CaseSpec):
    """The solver's :class:`~solver.coupling.coupled.CouplingConfig` (defaults if no section)."""
    from solver.coupling.coupled import CouplingConfig

    hold = spec.bed.hold_time if spec.bed is not None else 0.0
    c = spec.coupling
    if c is None:
        return CouplingConfig(hold_until=hold)
    f = c.forces
    return CouplingConfig(substeps=c.substeps, force_updates=c.force_updates,
                          bandwidth=c.bandwidth, min_liquid_fraction=c.min_liquid_fraction,
                          two_way=c.two_way, pressure_gradient=f.pressure_gradient,
                          drag=f.drag, added_mass=f.added_mass, saffman=f.saffman,
                          magnus=f.magnus, torque=f.torque, hold_until=hold,
                          turbulence_damping_diameter=sauter_diameter(spec)
                          if c.turbulence_damping else 0.0,
                          turbulence_pore_diameter=sauter_diameter(spec)
                          if c.turbulence_pore_limit else 0.0,
                          turbulent_dispersion=c.turbulent_dispersion,
                          dispersion_lifetime=c.dispersion_lifetime,
                          dispersion_variances=tuple(c.dispersion_variances),
                          implicit_drag=c.implicit_drag, dispersion_seed=spec.run.seed)
