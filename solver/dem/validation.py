"""Validation cases of solver.dem (registered with solver.validation)."""
