"""The online loop over the network: ``/v1/dynamic``, a WebSocket session per controller.

The controller opens the session with a start message (its scenario, with moving obstacles),
then sends, at its control rate, its time, its configuration and the obstacle observations
it has; each tick is answered with the command: the motion to run from now. It is the closed
loop of ``contiplan dynamic`` (:class:`~contiplan.dynamic.replanner.Replanner`: keep, wait,
replan, or stop safely) with the robot on the other side of the socket, and the same safe
stop on stale input: while the latest observation of a moving obstacle is older than
``stale_after``, every answer is a hold with the reason.

Messages (JSON text frames; see docs/serve.md)::

    -> {"type": "start", "scenario" | "scene", "files"?, "start"?, "goal"?, "rate"?,
        "seed"?, "stale_after"?, "options"?}
    <- {"type": "started", "moving": [ids], "period_s", "dof", "horizon_s"}
    -> {"type": "tick", "t": s, "angles": [2N], "observations": [{"t", "id", "center"}]}
    <- {"type": "command", "t", "action", "changed", "safe_until", "reason", "stale",
        "at_goal", "path": {"t": [...], "angles": [[...]]}}
    <- {"type": "error", "error", "field"?}   (bad input; the session goes on)

Each session has a process of its own (the replanner's state lives there between ticks).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING, Any

from contiplan.errors import ContiplanError, InputError
from contiplan.service.bodies import DynamicStart, DynamicTick, parse_json, validate
from contiplan.service.children import Child, ChildDied

if TYPE_CHECKING:
    from fastapi import WebSocket

    from contiplan.service.app import Service

#: The longest wait [s] for a controller's next message before the session closes.
IDLE_TIMEOUT = 60.0
#: The longest wait [s] for a session's process to start (and warm up).
START_TIMEOUT = 300.0
#: The longest one tick may take [s] before the session is given up.
TICK_TIMEOUT = 30.0
#: WebSocket close codes: policy (bad start), try again later (sessions full).
POLICY, TRY_LATER, SERVER_ERROR = 1008, 1013, 1011


async def serve_session(websocket: WebSocket, service: Service) -> None:
    """Run one session: start its process, relay ticks and commands, end it with the
    socket (its process is stopped when the controller goes)."""
    from starlette.websockets import WebSocketDisconnect

    await websocket.accept()
    if service.sessions >= service.config.max_sessions:
        await _error_close(
            websocket,
            TRY_LATER,
            f"all {service.config.max_sessions} online-loop sessions are in use; try again later",
        )
        return
    service.sessions += 1
    child: Child | None = None
    try:
        raw = await asyncio.wait_for(websocket.receive_text(), IDLE_TIMEOUT)
        try:
            start = validate(
                DynamicStart, parse_json(raw.encode(), service.config.limits.max_depth)
            )
            if start.type != "start":
                raise InputError("type", start.type, 'the first message must be "start"')
            resolved = service.store.resolve(start)
        except ContiplanError as exc:
            await _error_close(websocket, POLICY, str(exc), getattr(exc, "field", None))
            return
        params = {
            "rate": start.rate,
            "seed": start.seed,
            "stale_after": start.stale_after,
            "options": start.options or {},
        }
        child = Child(session_main, (resolved.document, params), "contiplan-session")
        started = await asyncio.wait_for(child.receive(), START_TIMEOUT)
        await websocket.send_text(json.dumps(started, allow_nan=False))
        if started.get("type") == "error":
            await websocket.close(POLICY)
            return
        while True:
            raw = await asyncio.wait_for(websocket.receive_text(), IDLE_TIMEOUT)
            try:
                tick = validate(
                    DynamicTick, parse_json(raw.encode(), service.config.limits.max_depth)
                )
                if tick.type != "tick":
                    raise InputError("type", tick.type, 'must be "tick"')
            except ContiplanError as exc:
                await websocket.send_text(_error(str(exc), getattr(exc, "field", None)))
                continue
            child.send(tick.model_dump())
            answer = await asyncio.wait_for(child.receive(), TICK_TIMEOUT)
            await websocket.send_text(json.dumps(answer, allow_nan=False))
    except (WebSocketDisconnect, asyncio.CancelledError):
        pass
    except (TimeoutError, ChildDied) as exc:
        why = (
            "the controller sent nothing for too long"
            if isinstance(exc, TimeoutError)
            else f"the session's process stopped ({exc})"
        )
        with contextlib.suppress(Exception):
            await _error_close(websocket, SERVER_ERROR, why)
    finally:
        service.sessions -= 1
        if child is not None:
            child.kill()


async def _error_close(
    websocket: WebSocket, code: int, message: str, field: str | None = None
) -> None:
    await websocket.send_text(_error(message, field))
    await websocket.close(code)


def _error(message: str, field: str | None = None) -> str:
    body: dict[str, Any] = {"type": "error", "error": message}
    if field is not None:
        body["field"] = field
    return json.dumps(body)


# ------------------------------------------------------------------ the session's process


def session_main(conn: Connection, document: dict[str, Any], params: dict[str, Any]) -> None:
    """A session's process: build the replanner, warm it, then answer ticks."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        session = Session(document, params)
    except ContiplanError as exc:
        conn.send({"type": "error", "error": str(exc), **_field(exc)})
        return
    conn.send(session.started())
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        try:
            answer = session.tick(message)
        except ContiplanError as exc:
            answer = {"type": "error", "error": str(exc), **_field(exc)}
        conn.send(answer)


class Session:
    """The replanner of one controller, and the tracker of its observations.

    Args:
        document: the scenario (moving obstacles with a ``motion``, or observed ones).
        params: ``rate`` [Hz], ``seed``, ``stale_after`` [s], ``options`` (replanner
            options: :class:`~contiplan.dynamic.replanner.ReplannerOptions`' fields).

    Raises:
        InputError: a bad scenario or option; a robot on a stage (the loop has none).
    """

    def __init__(self, document: dict[str, Any], params: dict[str, Any]) -> None:
        import dataclasses

        from contiplan.dynamic.closed_loop import DEFAULT_STALE_AFTER
        from contiplan.dynamic.replanner import Replanner, ReplannerOptions
        from contiplan.dynamic.tracker import Tracker
        from contiplan.io.scenario_files import scenario_from_dict
        from contiplan.service.jobs import SOURCE

        scenario = scenario_from_dict(document, source=SOURCE)
        if scenario.robot.stage:
            raise InputError(
                "robot.insertion",
                list(scenario.robot.insertion or ()),
                "the online loop does not drive an insertion stage",
            )
        fields = {f.name for f in dataclasses.fields(ReplannerOptions)}
        options = dict(params.get("options") or {})
        for key in options:
            if key not in fields:
                raise InputError(
                    f"options.{key}",
                    options[key],
                    f"unknown option (options: {', '.join(sorted(fields))})",
                )
        if params.get("rate") is not None:
            options["rate"] = params["rate"]
        for key in ("waits", "retreats"):
            if isinstance(options.get(key), list):
                options[key] = tuple(options[key])
        try:
            self.options = ReplannerOptions(**options)
        except TypeError as exc:
            raise InputError("options", options, str(exc)) from None
        seed = params.get("seed") or 0
        if seed < 0:
            raise InputError("seed", seed, "must be a whole number >= 0")
        stale = params.get("stale_after")
        self.stale_after = DEFAULT_STALE_AFTER if stale is None else float(stale)
        if not (math.isfinite(self.stale_after) and self.stale_after > 0):
            raise InputError("stale_after", stale, "must be a finite number > 0 [s]")
        self.scenario = scenario
        self.replanner = Replanner.from_scenario(scenario, self.options, seed)
        self.replanner.warm(scenario.start)
        self.tracker = Tracker(max(1, len(scenario.scene.obstacles)), self.stale_after)
        self.moving = self.replanner.moving_ids
        self.first = True
        self.last_t = -math.inf
        self.dropped = 0

    def started(self) -> dict[str, Any]:
        return {
            "type": "started",
            "moving": list(self.moving),
            "period_s": self.options.period,
            "dof": self.scenario.robot.dof,
            "horizon_s": self.options.horizon,
            "stale_after_s": self.stale_after,
        }

    def tick(self, message: dict[str, Any]) -> dict[str, Any]:
        """The command for one tick (see the module's docstring)."""
        import numpy as np

        from contiplan.dynamic.observations import Dropped, parse_observation
        from contiplan.dynamic.timed_path import TimedPath
        from contiplan.robot.kinematics import tip

        t = float(message["t"])
        if t < self.last_t:
            raise InputError("t", t, f"must not go back (the last tick was at {self.last_t:g} s)")
        q = self.scenario.robot.check_configuration(
            np.asarray(message["angles"], dtype=float), "angles"
        )
        for obs in message.get("observations", []):
            try:
                self.tracker.add(
                    parse_observation(json.dumps(obs), len(self.scenario.scene.obstacles))
                )
            except (Dropped, TypeError, ValueError):
                self.dropped += 1
        self.last_t = t
        self.tracker.advance(max(t, self.tracker.now))
        stale = [i for i in self.tracker.stale(t) if i in self.moving]
        horizon = t + self.options.horizon
        at_goal = bool(
            np.linalg.norm(tip(self.scenario.robot, q) - np.asarray(self.scenario.goal.position))
            <= self.scenario.goal.tolerance
        )
        if stale:
            age = self.tracker.age(stale[0], t)
            reason = (
                f"safe stop: obstacle {stale[0]} was never observed"
                if math.isinf(age)
                else f"safe stop: the latest observation of obstacle {stale[0]} is {age:.3f} s "
                f"old (more than {self.stale_after:g} s)"
            )
            hold = TimedPath.hold(q, t, horizon)
            return _command(t, "hold", False, t, reason, True, at_goal, hold, self.dropped)
        centers, seen, velocities = self.tracker.state(max(t, self.tracker.now))
        ids = list(self.moving)
        budget = self.options.first_budget if self.first else None
        self.first = False
        command = self.replanner.update(t, q, (centers[ids], seen[ids], velocities[ids]), budget)
        path = command.path.between(t, max(t, command.path.end))
        return _command(
            t,
            command.action.value,
            command.changed,
            command.safe_until,
            command.reason,
            False,
            at_goal,
            path,
            self.dropped,
        )


def _command(
    t: float,
    action: str,
    changed: bool,
    safe_until: float,
    reason: str,
    stale: bool,
    at_goal: bool,
    path: Any,
    dropped: int,
) -> dict[str, Any]:
    from contiplan.io.records import jsonable

    return jsonable(
        {
            "type": "command",
            "t": t,
            "action": action,
            "changed": bool(changed),
            "safe_until": float(safe_until),
            "reason": reason,
            "stale": stale,
            "at_goal": at_goal,
            "dropped": dropped,
            "path": {"t": path.times.tolist(), "angles": path.angles.tolist()},
        }
    )


def _field(exc: ContiplanError) -> dict[str, Any]:
    field = getattr(exc, "field", None)
    return {} if field is None else {"field": field}
