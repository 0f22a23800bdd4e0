"""How the compiled DEM kernels are built: with fastmath, and cached, unless ``SEGSIM_FASTMATH=0``.

The contact and wall kernels are compiled with ``fastmath`` (numba lets LLVM reassociate
and contract floating-point arithmetic there), which makes them faster and rounds
differently from strict IEEE arithmetic; so a result may differ at round-off between CPUs
whose instruction sets LLVM uses differently. ``SEGSIM_FASTMATH=0`` in the environment
compiles them strictly instead, to measure how much that moves a result (docs/dem.md,
"Round-off and numba's cache"). Numba's cache does not tell the two builds apart (its key
is the function's bytecode and signature), so a strict build is never cached, and the bed
cache keys it apart (:func:`solver.cases.beds.bed_identity`).
"""

from __future__ import annotations

import os

#: fastmath for the DEM kernels (``SEGSIM_FASTMATH=0``: strict IEEE arithmetic)
FASTMATH: bool = os.environ.get("SEGSIM_FASTMATH", "1").strip() != "0"
#: numba's on-disk cache for them: only the fastmath build, which is what it holds
CACHE: bool = FASTMATH
