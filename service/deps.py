"""Dependencies shared by the routers: the service object and the token check."""

from __future__ import annotations

import secrets
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status

from service.jobs import Rejected, Service


def get_service(request: Request) -> Service:
    return request.app.state.service


def require_token(request: Request) -> None:
    """With a token configured, a mutating call needs ``Authorization: Bearer <token>``."""
    token = request.app.state.service.settings.api_token
    if not token:
        return
    scheme, _, given = request.headers.get("authorization", "").partition(" ")
    if scheme.lower() != "bearer" or not secrets.compare_digest(given.strip(), token):
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "a bearer token is required",
                            headers={"WWW-Authenticate": "Bearer"})


def http_error(exc: Rejected) -> HTTPException:
    """A :class:`Rejected` as the HTTP error (422 with one entry per field)."""
    if exc.status == 422:
        detail = [{"loc": ["body", field], "msg": msg, "type": "value_error"}
                  for field, msg in exc.problems] or [{"loc": ["body"], "msg": str(exc),
                                                       "type": "value_error"}]
        return HTTPException(422, detail)
    return HTTPException(exc.status, str(exc))


def answer(call, *args):
    """``call(*args)``, a :class:`Rejected` raised as its HTTP error."""
    try:
        return call(*args)
    except Rejected as exc:
        raise http_error(exc) from None


ServiceDep = Annotated[Service, Depends(get_service)]
Authorized = Depends(require_token)
