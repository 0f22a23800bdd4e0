"""The liquid phase: volume-averaged Navier-Stokes with k-epsilon turbulence."""
