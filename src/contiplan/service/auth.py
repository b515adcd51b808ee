"""Who may talk to the service: loopback by default, a bearer token otherwise.

``contiplan serve`` listens on the loopback address unless ``--host`` names another one, and
then only with ``--token-file``; with a token, every request (HTTP and WebSocket) must carry
``Authorization: Bearer <token>``, compared in constant time. An HTTP request without it is
answered 401; a WebSocket handshake without it is refused (the server answers 403).
"""

from __future__ import annotations

import hmac
import ipaddress
import os
from pathlib import Path

from contiplan.errors import InputError
from contiplan.service.http import App, Receive, Scope, Send, header, send_error

#: Bytes of a token file read at most (a token is a line, not a document).
MAX_TOKEN_BYTES = 4096


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and the loopback addresses (127.0.0.0/8, ::1)."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip().strip("[]")).is_loopback
    except ValueError:
        return False


def read_token(path: str | os.PathLike[str]) -> str:
    """The token in a file: its text without surrounding white space.

    Raises:
        InputError: the file cannot be read, is too long, or holds no token.
    """
    try:
        raw = Path(path).read_bytes()[: MAX_TOKEN_BYTES + 1]
    except OSError as exc:
        raise InputError("--token-file", str(path), f"cannot be read ({exc.strerror})") from None
    if len(raw) > MAX_TOKEN_BYTES:
        raise InputError("--token-file", str(path), f"is longer than {MAX_TOKEN_BYTES} bytes")
    try:
        token = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise InputError("--token-file", str(path), "is not UTF-8 text") from None
    if not token or any(c.isspace() for c in token):
        raise InputError("--token-file", str(path), "must hold one token (no spaces inside)")
    return token


def check_exposure(host: str, token: str | None) -> None:
    """Refuse to listen beyond loopback without a token.

    Raises:
        InputError: ``host`` is not a loopback address and there is no token.
    """
    if not is_loopback(host) and token is None:
        raise InputError(
            "--host",
            host,
            "is not a loopback address: give --token-file too, so that "
            "every request must carry the token",
        )


class BearerAuth:
    """ASGI middleware: with a token, a request without ``Authorization: Bearer <token>``
    gets 401 (HTTP) or a refused handshake (WebSocket); without a token it lets all in."""

    def __init__(self, app: App, token: str | None) -> None:
        self.app = app
        self._expected = None if token is None else f"Bearer {token}".encode()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if self._expected is None or scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        given = header(scope, b"authorization") or b""
        if hmac.compare_digest(given, self._expected):
            await self.app(scope, receive, send)
            return
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008})
            return
        await send_error(
            send,
            401,
            "missing or wrong token: send 'Authorization: Bearer <token>'",
            {"WWW-Authenticate": "Bearer"},
        )
