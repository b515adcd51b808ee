"""What every answer of the service shares: the error body, and sending one from ASGI
middleware (before the application runs).

Every error is ``{"error": "<message>"}`` (a bad field's message names the field and the
value, as the command line's do), with ``field`` added when one field is at fault.
"""

from __future__ import annotations

import json
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

#: ASGI's callables and scope, as plain types (no framework needed).
Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
App = Callable[[Scope, Receive, Send], Awaitable[None]]


def error_body(message: str, field: str | None = None) -> bytes:
    """``{"error": message}`` (and ``field``) as JSON bytes."""
    body: dict[str, Any] = {"error": " ".join(message.split("\n"))}
    if field is not None:
        body["field"] = field
    return json.dumps(body).encode()


async def send_error(
    send: Send, status: int, message: str, headers: dict[str, str] | None = None
) -> None:
    """Answer an HTTP request with ``status`` and the error body, from middleware."""
    body = error_body(message)
    raw = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    raw += [(k.lower().encode(), v.encode()) for k, v in (headers or {}).items()]
    await send({"type": "http.response.start", "status": status, "headers": raw})
    await send({"type": "http.response.body", "body": body})


def header(scope: Scope, name: bytes) -> bytes | None:
    """The first value of header ``name`` (lower case) of a request, or None."""
    for key, value in scope.get("headers", ()):
        if key == name:
            return bytes(value)
    return None
