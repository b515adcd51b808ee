"""A client of the planning service (``contiplan serve``), for notebooks and programs.

It needs nothing but the standard library (``websockets`` for :meth:`Client.dynamic` only)
and imports no planner: ``import contiplan.client`` is quick. ::

    from contiplan.client import Client

    with Client("http://127.0.0.1:8750") as service:
        plan = service.plan("paper-single", seed=3)     # what `contiplan plan --json` prints
        print(plan["status"], plan["tip_error_mm"], len(plan["waypoints"]))
        scene = service.upload("my-scene.toml")         # its meshes and clouds sent along
        plan = service.plan(scene=scene, start={"angles": [0.1, 0, 0, 0]})

A scenario is given as a built-in scenario's name, a path to a ``.toml``/``.json`` file, a
document (a mapping, as in a file), or a :class:`contiplan.Scenario`. The mesh and cloud
files it names are read here and sent with it (the service reads no file a request names);
a name with no file here is sent as it is, for a service started with ``--data-dir``.
An answer other than 2xx raises :class:`ServiceError` with the service's message, which
names the field and the value for bad input. A client holds one connection (kept alive):
use one client per thread.
"""

from __future__ import annotations

import base64
import contextlib
import http.client
import json
import os
import tomllib
import urllib.parse
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Self, TypedDict

from contiplan.errors import ContiplanError

#: The service's default address.
DEFAULT_URL = "http://127.0.0.1:8750"


class ServiceError(ContiplanError):
    """The service refused a request, failed it, or could not be reached.

    Attributes:
        status: the HTTP status (None when the service could not be reached).
        message: the service's message (for 422: the field and the value).
        field: the field at fault, when the service named one.
        retry_after: for 503, the seconds the service asked to wait.
    """

    def __init__(
        self,
        status: int | None,
        message: str,
        field: str | None = None,
        retry_after: float | None = None,
    ) -> None:
        self.status = status
        self.message = message
        self.field = field
        self.retry_after = retry_after
        super().__init__(message if status is None else f"{message} (HTTP {status})")

    def __reduce__(self) -> tuple[object, ...]:
        return (type(self), (self.status, self.message, self.field, self.retry_after))


class Trajectory(TypedDict):
    """The smoothed, timed path: times [s], angles [rad], cable changes [mm], tips [mm]."""

    t: list[float]
    angles: list[list[float]]
    cable_length_changes: list[list[float]]
    tip: list[list[float]]


class PlanRecord(TypedDict, total=False):
    """What ``contiplan plan --json`` prints (there are more keys): the plan's report
    (``raw`` figures are the planner's path's, ``trajectory_`` ones the delivered
    trajectory's; ``shape_deviation_mm`` only for a robot on an insertion stage), the path,
    the trajectory, the scenario. Times [s], lengths and clearances [mm], angles [rad]."""

    status: str
    reason: str
    planner: str
    seed: int
    iterations: int
    planning_time_s: float
    tip_error_mm: float
    min_clearance_mm: float | None
    margin_mm: float
    waypoints: list[list[float]]
    trajectory: Trajectory
    scenario: dict[str, Any]
    raw_waypoints: int
    tip_path_mm: float
    joint_path_rad: float
    trajectory_method: str
    trajectory_knots: int
    trajectory_duration_s: float
    trajectory_max_joint_speed_rad_s: float
    trajectory_peak_joint_speed_rad_s: float
    trajectory_tip_path_mm: float
    trajectory_joint_path_rad: float
    trajectory_min_clearance_mm: float | None
    trajectory_verified: bool
    shape_deviation_mm: dict[str, float] | None


class FkRecord(TypedDict, total=False):
    """What ``contiplan fk --json`` prints for one configuration."""

    angles: list[float]
    within_limits: bool
    tip: list[float]
    disk_centers: list[list[float]]
    cable_length_changes: list[float]
    clearance_mm: float | None
    free: bool | None


class Clearances(TypedDict):
    """Clearance [mm] per configuration (None without obstacles), free, within limits."""

    clearance_mm: list[float | None]
    free: list[bool | None]
    within_limits: list[bool]


ScenarioLike = str | os.PathLike[str] | Mapping[str, Any] | Any


class _Closing:
    """``with``: the object's ``close()`` runs when the block ends."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


class Client(_Closing):
    """A connection to a planning service.

    Args:
        url: the service's address, e.g. ``http://127.0.0.1:8750``.
        token: the bearer token, when the service asks for one.
        timeout: the longest wait [s] for an answer.
    """

    def __init__(
        self, url: str = DEFAULT_URL, token: str | None = None, timeout: float = 120.0
    ) -> None:
        parts = urllib.parse.urlsplit(url if "://" in url else f"http://{url}")
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ServiceError(None, f"url = {url!r}: must be http://HOST:PORT")
        self.url = f"{parts.scheme}://{parts.netloc}"
        self._secure = parts.scheme == "https"
        self._host = parts.hostname
        self._port = parts.port or (443 if self._secure else 80)
        self._base = parts.path.rstrip("/")
        self.timeout = timeout
        self._headers = {"Content-Type": "application/json", "Accept": "application/json"}
        if token is not None:
            self._headers["Authorization"] = f"Bearer {token}"
        self._conn: http.client.HTTPConnection | None = None

    # ------------------------------------------------------------------ endpoints

    def health(self) -> dict[str, Any]:
        """``GET /v1/health``."""
        return self._json("GET", "/v1/health")

    def ready(self) -> bool:
        """True when the service's workers are warm (``GET /v1/ready`` is 200)."""
        try:
            self._json("GET", "/v1/ready")
        except ServiceError as exc:
            if exc.status == 503:
                return False
            raise
        return True

    def plan(
        self,
        scenario: ScenarioLike = None,
        *,
        scene: str | None = None,
        start: Mapping[str, Any] | None = None,
        goal: Mapping[str, Any] | None = None,
        planner: str | None = None,
        seed: int | None = None,
        options: Mapping[str, Any] | None = None,
        margin: float | None = None,
    ) -> PlanRecord:
        """Plan (``POST /v1/plan``): the record ``contiplan plan --json`` prints.

        Args:
            scenario: the scenario (see the module's docstring), or None with ``scene``.
            scene: a scene's id from :meth:`upload`.
            start, goal: the scenario's ``[start]`` and ``[goal]`` tables for this request.
            planner, seed, options, margin: as ``contiplan plan``'s options.
        """
        body = self._target(scenario, scene, start, goal)
        body.update(_given(planner=planner, seed=seed, options=options, margin=margin))
        names = body.pop("_names", {})
        record = self._json("POST", "/v1/plan", body)
        for table in record.get("scenario", {}).get("obstacles", []):
            if table.get("file") in names:
                table["file"] = names[table["file"]]
        return record

    def fk(
        self,
        angles: Sequence[Sequence[float]],
        scenario: ScenarioLike = None,
        *,
        scene: str | None = None,
    ) -> list[FkRecord]:
        """Forward kinematics of configurations (n, 2N) [rad] (``POST /v1/fk``)."""
        body = self._target(scenario, scene)
        body.pop("_names", None)
        body["angles"] = [[float(v) for v in row] for row in angles]
        return self._json("POST", "/v1/fk", body)["results"]

    def clearance(
        self,
        angles: Sequence[Sequence[float]],
        scenario: ScenarioLike = None,
        *,
        scene: str | None = None,
    ) -> Clearances:
        """Clearance [mm] of configurations (n, 2N) [rad] (``POST /v1/clearance``)."""
        body = self._target(scenario, scene)
        body.pop("_names", None)
        body["angles"] = [[float(v) for v in row] for row in angles]
        return self._json("POST", "/v1/clearance", body)

    def ik(
        self,
        scenario: ScenarioLike = None,
        *,
        scene: str | None = None,
        seed: int | None = None,
        tolerance: float | None = None,
    ) -> dict[str, Any]:
        """A free configuration with the tip at the goal (``POST /v1/ik``)."""
        body = self._target(scenario, scene)
        body.pop("_names", None)
        body.update(_given(seed=seed, tolerance=tolerance))
        return self._json("POST", "/v1/ik", body)

    def upload(self, scenario: ScenarioLike) -> str:
        """Keep a scenario and its files on the service (``POST /v1/scenes``); its id."""
        body = self._target(scenario, None)
        body.pop("_names", None)
        return str(self._json("POST", "/v1/scenes", body)["scene"])

    def metrics(self) -> str:
        """``GET /v1/metrics``: Prometheus' text format."""
        status, headers, raw = self._request("GET", "/v1/metrics", None)
        _raise_for(status, headers, raw)
        return raw.decode("utf-8")

    def dynamic(
        self, scenario: ScenarioLike = None, *, scene: str | None = None, **start: Any
    ) -> DynamicSession:
        """Open an online-loop session (``/v1/dynamic``, a WebSocket); ``start`` holds the
        start message's other fields (``rate``, ``seed``, ``stale_after``, ``options``)."""
        body = self._target(scenario, scene)
        body.pop("_names", None)
        return DynamicSession(self, {"type": "start", **body, **start})

    # ------------------------------------------------------------------ plumbing

    def request(self, method: str, path: str, body: Any = None) -> tuple[int, bytes]:
        """Send one request; (status, body) without raising for the status."""
        status, _, raw = self._request(method, path, body)
        return status, raw

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def _json(self, method: str, path: str, body: Any = None) -> Any:
        status, headers, raw = self._request(method, path, body)
        _raise_for(status, headers, raw)
        return json.loads(raw)

    def _request(self, method: str, path: str, body: Any) -> tuple[int, dict[str, str], bytes]:
        data = None if body is None else json.dumps(body, allow_nan=False).encode()
        for attempt in (0, 1):
            fresh = self._conn is None
            if self._conn is None:
                cls = http.client.HTTPSConnection if self._secure else http.client.HTTPConnection
                self._conn = cls(self._host, self._port, timeout=self.timeout)
            try:
                # refused before the whole body was sent (413): read why all the same
                with contextlib.suppress(BrokenPipeError, ConnectionResetError):
                    self._conn.request(method, self._base + path, data, self._headers)
                response = self._conn.getresponse()
                raw = response.read()
                headers = {k.lower(): v for k, v in response.getheaders()}
                if headers.get("connection", "").lower() == "close":
                    self.close()
                return response.status, headers, raw
            except (http.client.RemoteDisconnected, ConnectionResetError, BrokenPipeError):
                self.close()
                if fresh or attempt:  # a kept-alive connection may have been closed: retry once
                    raise ServiceError(
                        None, f"the service at {self.url} closed the connection"
                    ) from None
            except OSError as exc:
                self.close()
                raise ServiceError(
                    None, f"cannot reach the service at {self.url} ({exc.strerror or exc})"
                ) from None
        raise AssertionError("unreachable")

    def _target(
        self,
        scenario: ScenarioLike,
        scene: str | None,
        start: Mapping[str, Any] | None = None,
        goal: Mapping[str, Any] | None = None,
    ) -> dict[str, Any]:
        body: dict[str, Any] = {}
        if scene is not None:
            body["scene"] = scene
        if scenario is not None:
            document, files, names = scenario_document(scenario)
            body["scenario"] = document
            if files:
                body["files"] = files
            body["_names"] = names
        if start is not None:
            body["start"] = dict(start)
        if goal is not None:
            body["goal"] = dict(goal)
        return body


class DynamicSession(_Closing):
    """An online-loop session: send the robot's state and observations each tick, get the
    command (see docs/serve.md for the messages). Use it as a context manager."""

    def __init__(self, client: Client, start: dict[str, Any]) -> None:
        from websockets.sync.client import connect

        scheme = "wss" if client._secure else "ws"
        headers = {k: v for k, v in client._headers.items() if k == "Authorization"}
        self._connecting = connect(
            f"{scheme}://{client._host}:{client._port}{client._base}/v1/dynamic",
            additional_headers=headers,
            open_timeout=client.timeout,
            max_size=None,
        )
        self._socket = self._connecting.__enter__()
        self._timeout = client.timeout
        #: The service's answer to the start message (``moving``, ``period_s``, ...).
        self.started = self._exchange(start)

    def tick(
        self, t: float, angles: Sequence[float], observations: Sequence[Mapping[str, Any]] = ()
    ) -> dict[str, Any]:
        """One control tick: time [s], configuration [rad], observations since the last
        tick (``{"t", "id", "center"}``); the command to run from now."""
        return self._exchange(
            {
                "type": "tick",
                "t": float(t),
                "angles": [float(v) for v in angles],
                "observations": [dict(o) for o in observations],
            }
        )

    def close(self) -> None:
        self._connecting.__exit__(None, None, None)

    def _exchange(self, message: dict[str, Any]) -> dict[str, Any]:
        self._socket.send(json.dumps(message, allow_nan=False))
        answer = json.loads(self._socket.recv(timeout=self._timeout))
        if answer.get("type") == "error":
            raise ServiceError(422, answer.get("error", ""), answer.get("field"))
        return answer


def scenario_document(scenario: ScenarioLike) -> tuple[Any, dict[str, str], dict[str, str]]:
    """(what to send as ``scenario``, its ``files``, sent name -> the name given) for a
    built-in's name, a scenario file, a document or a :class:`contiplan.Scenario`.

    Raises:
        ServiceError: a file that cannot be read.
    """
    base: Path | None = None
    if hasattr(scenario, "robot") and hasattr(scenario, "scene"):  # a contiplan.Scenario
        from contiplan.io.scenario_files import scenario_to_dict

        document: Any = scenario_to_dict(scenario)  # type: ignore[arg-type]
    elif isinstance(scenario, Mapping):
        document = json.loads(json.dumps(scenario, allow_nan=False))
    elif isinstance(scenario, str | os.PathLike) and Path(scenario).is_file():
        path = Path(scenario)
        document, base = _read_document(path), path.parent
    elif isinstance(scenario, str):
        return scenario, {}, {}  # a built-in scenario's name: the service has it
    else:
        raise ServiceError(
            None, f"scenario = {str(scenario)[:80]!r}: no such file, and not a scenario"
        )
    files: dict[str, str] = {}
    names: dict[str, str] = {}
    for table in _obstacles(document):
        given = table["file"]
        path = Path(given)
        if not path.is_absolute() and base is not None:
            path = base / path
        if not path.is_file():
            continue  # not here: perhaps in the service's data folder (--data-dir)
        name = path.name
        while name in files and names[name] != given:
            name = f"_{name}"
        try:
            files[name] = base64.b64encode(path.read_bytes()).decode("ascii")
        except OSError as exc:
            raise ServiceError(
                None, f"obstacle file {given!r}: cannot be read ({exc.strerror})"
            ) from None
        names[name] = given
        table["file"] = name
    return document, files, names


def _obstacles(document: Any) -> Iterator[dict[str, Any]]:
    obstacles = document.get("obstacles") if isinstance(document, dict) else None
    for table in obstacles if isinstance(obstacles, list) else []:
        if isinstance(table, dict) and isinstance(table.get("file"), str):
            yield table


def _read_document(path: Path) -> Any:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ServiceError(None, f"{path}: cannot be read ({exc.strerror})") from None
    try:
        return tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ServiceError(None, f"{path}: not a scenario file ({exc})") from None


def _given(**values: Any) -> dict[str, Any]:
    return {
        k: (dict(v) if isinstance(v, Mapping) else v) for k, v in values.items() if v is not None
    }


def _raise_for(status: int, headers: Mapping[str, str], raw: bytes) -> None:
    if 200 <= status < 300:
        return
    try:
        body = json.loads(raw)
        message, field = str(body.get("error", raw[:200])), body.get("field")
    except (ValueError, AttributeError):
        message, field = raw[:200].decode("utf-8", "replace") or f"HTTP {status}", None
    retry = headers.get("retry-after")
    raise ServiceError(status, message, field, float(retry) if retry else None)
