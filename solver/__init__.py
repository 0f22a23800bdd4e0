"""segsim: parallel CFD-DEM simulation of size segregation under oscillating flow."""

__version__ = "0.1.0"
