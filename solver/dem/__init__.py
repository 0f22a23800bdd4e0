"""The solid phase: DEM spheres with spring-dashpot contacts, walls and periodic ends.

Modules: ``contact`` (law and pair tables), ``walls`` (wall meshes), ``kernels`` (numba),
``particles`` (storage, the particle box, checkpoint state), ``ghosts`` (ghosts and
migration), ``system`` (``DemSystem`` and its time step), ``insertion`` (initial beds).
Nothing is imported here, so that ``solver.dem.contact`` stays cheap to import.
"""
