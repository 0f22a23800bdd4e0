"""Validation cases of solver.grid (registered with solver.validation)."""
