"""Validation cases of solver.fluid (registered with solver.validation)."""
