"""Boundary-fitted curvilinear multi-block grids."""
