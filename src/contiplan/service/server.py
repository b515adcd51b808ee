"""Running the service: uvicorn on the configured address, one line on stderr when it
listens, and a graceful stop.

On SIGTERM or Ctrl-C the server stops accepting connections, finishes the requests in flight
(for ``DRAIN_TIMEOUT`` seconds at most), then stops the workers and deletes its scenes'
files.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any

import uvicorn

from contiplan.service.app import create_app
from contiplan.service.config import ServiceConfig

#: The longest [s] a stop waits for the requests in flight.
DRAIN_TIMEOUT = 60


class _Server(uvicorn.Server):
    """uvicorn's server, saying where it listens once it does (the port chosen, for 0)."""

    def __init__(self, config: uvicorn.Config, workers: int) -> None:
        super().__init__(config)
        self.workers = workers

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        """SIGTERM and SIGINT stop the server gracefully (a second SIGINT at once), and the
        command then exits 0: a stop asked for is not a failure (uvicorn would raise the
        signal again once stopped)."""
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        previous = {
            sig: signal.signal(sig, self.handle_exit) for sig in (signal.SIGINT, signal.SIGTERM)
        }
        try:
            yield
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)

    async def startup(self, sockets: Any = None) -> None:
        await super().startup(sockets)
        if self.should_exit:
            return
        for server in getattr(self, "servers", [])[:1]:
            for sock in server.sockets[:1]:
                host, port = sock.getsockname()[:2]
                shown = f"[{host}]" if ":" in host else host
                print(
                    f"contiplan serve: listening on http://{shown}:{port} "
                    f"({self.workers} workers warming up)",
                    file=sys.stderr,
                    flush=True,
                )


def run(config: ServiceConfig) -> None:
    """Serve until stopped (SIGTERM, SIGINT)."""
    app, _ = create_app(config)
    server = _Server(
        uvicorn.Config(
            app,
            host=config.host,
            port=config.port,
            lifespan="on",
            log_level="warning",
            access_log=False,
            ws_max_size=config.max_body,
            timeout_graceful_shutdown=DRAIN_TIMEOUT,
            server_header=False,
            ws_per_message_deflate=False,
        ),
        config.workers,
    )
    server.run()
    if not server.started:
        raise SystemExit(1)
