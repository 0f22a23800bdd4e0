"""The reference case's fixed numbers, defined once (docs/model.md §5).

The pipe, the liquid and the bidisperse mix of the paper's experiment. Grid defaults, case
defaults, the validation problems and the shipped cases all take them from here.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Inner diameter and length of the horizontal pipe (m); the axis is periodic.
PIPE_DIAMETER = 0.05
PIPE_LENGTH = 0.09

#: Water at 20 °C: density (kg/m³) and kinematic viscosity (m²/s).
WATER_DENSITY = 998.2
WATER_VISCOSITY = 1.004e-6

#: Gravity (m/s²), along -z.
GRAVITY = 9.81

#: Specific gravity of both species, and the grain density it gives (kg/m³).
SPECIFIC_GRAVITY = 2.0
GRAIN_DENSITY = SPECIFIC_GRAVITY * WATER_DENSITY


@dataclass(frozen=True)
class Grains:
    """One species of the reference mix: name, diameter (m), density (kg/m³), count."""

    name: str
    diameter: float
    density: float
    count: int


#: The reference mix: 1,067 S grains of 2 mm and 533 L grains of 3 mm.
MIX = (Grains("S", 0.002, GRAIN_DENSITY, 1067), Grains("L", 0.003, GRAIN_DENSITY, 533))
