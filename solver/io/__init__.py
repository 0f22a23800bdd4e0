"""Output: HDF5 snapshots, zarr metrics, checkpoints."""
