"""Dependencies shared by the routers: the service object, the token checks, and the error
answers each route declares in the OpenAPI document."""

from __future__ import annotations

import secrets
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Request, status

from service.jobs import Rejected, Service
from service.models import ErrorMessage, ValidationErrors


def get_service(request: Request) -> Service:
    return request.app.state.service


def _check_token(request: Request) -> None:
    token = request.app.state.service.settings.api_token
    scheme, _, given = request.headers.get("authorization", "").partition(" ")
    if scheme.lower() != "bearer" or not secrets.compare_digest(given.strip().encode(),
                                                                token.encode()):
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "a bearer token is required",
                            headers={"WWW-Authenticate": "Bearer"})


def require_token(request: Request) -> None:
    """With a token configured, a mutating call needs ``Authorization: Bearer <token>``."""
    if request.app.state.service.settings.api_token:
        _check_token(request)


def require_read_token(request: Request) -> None:
    """Off loopback a read needs the token too, unless reads are public
    (:attr:`Settings.reads_need_token`)."""
    if request.app.state.service.settings.reads_need_token:
        _check_token(request)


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


#: What each error status means, for the OpenAPI document.
_ERRORS: dict[int, tuple[str, type]] = {
    400: ("the body could not be read (not UTF-8 JSON)", ErrorMessage),
    401: ("a bearer token is required (a mutating call when the service has a token; off "
          "loopback every call, unless reads are public)", ErrorMessage),
    404: ("no such case, sweep, figure or output (yet)", ErrorMessage),
    409: ("not in a state for it (cancel: not queued or running; resume: active or "
          "finished)", ErrorMessage),
    422: ("invalid: each field named by its dotted path", ValidationErrors),
    429: ("the queue is full; nothing was written", ErrorMessage),
}


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """The ``responses`` entries of these error statuses."""
    return {code: {"description": _ERRORS[code][0], "model": _ERRORS[code][1]}
            for code in codes}


ServiceDep = Annotated[Service, Depends(get_service)]
Authorized = Depends(require_token)
ReadAuthorized = Depends(require_read_token)
