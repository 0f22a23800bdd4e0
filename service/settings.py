"""The service's settings: from ``SEGSIM_*`` environment variables, or given directly.

| variable | default | meaning |
|---|---|---|
| ``SEGSIM_HOST`` | 127.0.0.1 | address to bind (``segsim serve --host``) |
| ``SEGSIM_PORT`` | 8000 | port |
| ``SEGSIM_SCHEDULER`` | none | Dask scheduler address; none starts a local cluster |
| ``SEGSIM_DATA`` | ``./segsim-data`` | data directory: jobs, cases, sweeps, beds |
| ``SEGSIM_API_TOKEN`` | none | bearer token of every mutating call; needed off loopback |
| ``SEGSIM_PUBLIC_READS`` | false | off loopback, let anyone read (GET) without the token |
| ``SEGSIM_MAX_PARTICLES`` | 20000 | per case |
| ``SEGSIM_MAX_GRID_CELLS`` | 200000 | n_cross² x n_axial per case |
| ``SEGSIM_MAX_SIMULATED_S`` | 10.0 | simulated time per case (s) |
| ``SEGSIM_MAX_QUEUED`` | 32 | cases queued or running at once (a sweep's count one each) |
| ``SEGSIM_MAX_RANKS`` | 16 | MPI ranks of one case (more would wait for slots no worker has) |
| ``SEGSIM_RANKS`` | 2 (capped) | ranks of a case without ``run.ranks``; unset: as ``segsim run`` |
| ``SEGSIM_RETRIES`` | 2 | further attempts of a case task that raised |
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

LOOPBACK = ("127.0.0.1", "localhost", "::1")


class Settings(BaseSettings):
    """What the service binds to, where it keeps its data, and its limits."""

    model_config = SettingsConfigDict(env_prefix="SEGSIM_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    scheduler: str | None = None
    data: Path = Path("segsim-data")
    api_token: str | None = None
    public_reads: bool = False
    max_particles: int = Field(20_000, ge=1)
    max_grid_cells: int = Field(200_000, ge=1)
    max_simulated_s: float = Field(10.0, gt=0)
    max_queued: int = Field(32, ge=1)
    max_ranks: int = Field(16, ge=1)
    ranks: int | None = Field(None, ge=1)
    retries: int = Field(2, ge=0)

    @property
    def loopback(self) -> bool:
        return self.host in LOOPBACK

    @property
    def reads_need_token(self) -> bool:
        """Off loopback every call needs the token, reads too, unless the operator opted in
        to public reads (``SEGSIM_PUBLIC_READS``): the specs, metrics and figures of every
        case are there for anyone who can reach the port otherwise."""
        return bool(self.api_token) and not self.loopback and not self.public_reads

    def check_binding(self) -> None:
        """Refuse a non-loopback address without a token (raises ValueError)."""
        if not self.loopback and not self.api_token:
            raise ValueError(f"refusing to listen on {self.host} without a token: set "
                             "SEGSIM_API_TOKEN (every call must then carry "
                             "'Authorization: Bearer <token>'), or bind to 127.0.0.1")
