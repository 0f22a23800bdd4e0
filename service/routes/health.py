"""``/health``: the scheduler, its workers and MPI slots, free disk, jobs by state."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from service.deps import ServiceDep
from service.models import Health

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health,
            summary="Is the scheduler reachable; workers, slots, free disk")
def health(service: ServiceDep) -> dict[str, Any]:
    """Open to everyone, also off loopback (a probe has no token): it tells no case's
    spec or results, only how many jobs are in each state."""
    return service.health()
