"""Entry points of the checks that need several MPI ranks, one module per phase.

Each is started by the tests and validation cases through
:func:`solver.parallel.launch.run_mpi` (``mpiexec -n N python -m solver.validation.mpi.X``)
and writes what it measured on rank 0 to a file: ``dem`` (decomposition equality, migration,
restart), ``fluid`` (decomposition, non-matching interfaces, benchmark flow), ``halo`` (the
exchanger's fill/accumulate transpose, the liquid's bit-for-bit restart).
"""
