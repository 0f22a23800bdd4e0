"""Everything that touches MPI: launching ranks, slab decomposition, halo messages."""
