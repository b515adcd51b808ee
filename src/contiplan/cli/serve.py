"""``contiplan serve``: the planning service (HTTP/JSON and a WebSocket; docs/serve.md).

FastAPI and uvicorn are imported when the command runs, not when the command line starts.
"""

from __future__ import annotations

import os

import click

from contiplan.validate import positive

#: A megabyte of --max-body [bytes] (2^20, as WebSocket servers count their frames).
MB = 1 << 20
#: The address the service listens on unless --host names another.
DEFAULT_HOST = "127.0.0.1"


@click.command()
@click.option(
    "--host",
    default=None,
    metavar="ADDRESS",
    help=f"Address to listen on (default {DEFAULT_HOST}); any address that is not "
    "loopback needs --token-file.",
)
@click.option(
    "--port",
    type=click.IntRange(0, 65535),
    default=8750,
    show_default=True,
    help="TCP port (0: any free port, printed on stderr).",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=None,
    help="Planning worker processes (default: one per CPU).",
)
@click.option(
    "--token-file",
    type=click.Path(dir_okay=False),
    default=None,
    metavar="FILE",
    help="A file holding the token every request must send as 'Authorization: Bearer <token>'.",
)
@click.option(
    "--max-body",
    type=float,
    default=16.0,
    show_default=True,
    metavar="MB",
    help="Largest request body [MB of 2^20 bytes]; larger ones are answered 413.",
)
@click.option(
    "--queue",
    type=click.IntRange(min=0),
    default=64,
    show_default=True,
    help="Requests that may wait for a worker; one more is answered 503.",
)
@click.option(
    "--time-limit",
    type=float,
    default=10.0,
    show_default=True,
    metavar="S",
    help="The longest a planner may run for one request [s].",
)
@click.option(
    "--data-dir",
    type=click.Path(file_okay=False, exists=True),
    default=None,
    help="A folder whose mesh and cloud files requests may name (by default the "
    "service opens no file a request names).",
)
@click.option(
    "--max-sessions",
    type=click.IntRange(min=0),
    default=2,
    show_default=True,
    help="Online-loop (WebSocket) sessions at the same time.",
)
def serve(
    host: str | None,
    port: int,
    workers: int | None,
    token_file: str | None,
    max_body: float,
    queue: int,
    time_limit: float,
    data_dir: str | None,
    max_sessions: int,
) -> None:
    """Serve planning over HTTP/JSON: /v1/plan answers what `plan --json` prints.

    Warm worker processes answer in milliseconds; see /openapi.json, and docs/serve.md for
    every endpoint and a curl session. Stops on SIGTERM or Ctrl-C after the requests in
    flight. Bad options exit with status 2 before listening.
    """
    from pathlib import Path

    from contiplan.service.auth import check_exposure, read_token
    from contiplan.service.config import ServiceConfig

    token = read_token(token_file) if token_file is not None else None
    address = DEFAULT_HOST if host is None else host
    check_exposure(address, token)
    body = int(positive("--max-body", max_body, "MB") * MB)
    config = ServiceConfig(
        host=address,
        port=port,
        workers=workers or _cpus(),
        queue=queue,
        max_body=body,
        time_limit=positive("--time-limit", time_limit, "s"),
        token=token,
        data_dir=None if data_dir is None else Path(data_dir),
        max_sessions=max_sessions,
    )
    from contiplan.service.server import run

    run(config)


def _cpus() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)
