"""The service's settings (:class:`ServiceConfig`) and the limits requests are held to
(:class:`Limits`).

A request the limits refuse is answered 422 (413 for a body over ``max_body``) before any
worker sees it: the limits keep one request from taking the machine's memory or a worker's
time away from the others.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from contiplan.errors import InputError
from contiplan.validate import count, positive

#: Default port of ``contiplan serve``.
DEFAULT_PORT = 8750
#: Default largest request body [MB of 2^20 bytes].
DEFAULT_MAX_BODY_MB = 16.0


@dataclass(frozen=True)
class Limits:
    """How large a request may be (each bound is checked before any work).

    Attributes:
        max_depth: deepest nesting of lists and objects in a body.
        max_segments: segments of a robot.
        max_disks: spacer disks per segment.
        max_obstacles: obstacle entries of a scenario.
        max_configurations: configurations of one fk or clearance request.
        max_files: mesh and cloud files of one request or scene.
        max_count_option: largest whole-number planner option (iterations, nodes, ...).
        min_grid_resolution: finest grid spacing [mm] a mesh or cloud may ask for.
        max_scenes: scenes kept; the least recently used one goes when another comes.
    """

    max_depth: int = 32
    max_segments: int = 16
    max_disks: int = 64
    max_obstacles: int = 10_000
    max_configurations: int = 10_000
    max_files: int = 16
    max_count_option: int = 10_000_000
    min_grid_resolution: float = 0.5
    max_scenes: int = 256


@dataclass(frozen=True)
class ServiceConfig:
    """How ``contiplan serve`` runs.

    Attributes:
        host: address to listen on (loopback unless named).
        port: TCP port (0: any free port).
        workers: planning worker processes.
        queue: requests waiting for a worker at most; one more is answered 503.
        max_body: largest request body [bytes] (413 beyond).
        time_limit: the longest [s] a planner may run for one request; a request's own
            ``options.time_limit`` may only ask for less.
        token: the bearer token every request must carry, or None (loopback only).
        data_dir: a folder whose files requests may name (meshes, clouds), or None: then
            the service opens no file a request names.
        max_sessions: WebSocket sessions of the online loop at the same time.
        warm: plan a built-in scenario once in every worker before it takes requests.
        limits: request sizes (:class:`Limits`).
    """

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    workers: int = 2
    queue: int = 64
    max_body: int = int(DEFAULT_MAX_BODY_MB * (1 << 20))
    time_limit: float = 10.0
    token: str | None = field(default=None, repr=False)
    data_dir: Path | None = None
    max_sessions: int = 2
    warm: bool = True
    limits: Limits = Limits()

    def __post_init__(self) -> None:
        count("--workers", self.workers)
        count("--queue", self.queue, minimum=0)
        count("--max-body", self.max_body)
        count("--max-sessions", self.max_sessions, minimum=0)
        positive("--time-limit", self.time_limit, "s")
        if (
            isinstance(self.port, bool)
            or not isinstance(self.port, int)
            or not 0 <= self.port <= 65535
        ):
            raise InputError("--port", self.port, "must be a whole number in [0, 65535]")
        if self.token is not None and not self.token:
            raise InputError("--token-file", "", "holds no token")
        if self.data_dir is not None and not Path(self.data_dir).is_dir():
            raise InputError("--data-dir", str(self.data_dir), "is not a folder")
