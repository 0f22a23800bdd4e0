"""``/health``: the scheduler, its workers and MPI slots, free disk, jobs by state."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from service.deps import ServiceDep

router = APIRouter(tags=["health"])


@router.get("/health", summary="Is the scheduler reachable; workers, slots, free disk")
def health(service: ServiceDep) -> dict[str, Any]:
    return service.health()
