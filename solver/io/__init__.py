"""Files a run writes: HDF5 particle snapshots (`snapshots`), checkpoints (`checkpoint`),
error reports (`errors`)."""
