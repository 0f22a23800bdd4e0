"""Shared pytest set-up."""

import os

# Numba threads: the suite runs on 2 cores and MPI tests start their own ranks.
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
