"""HTTP service (FastAPI) accepting cases and returning zarr-stored metrics."""
