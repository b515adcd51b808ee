"""The endpoints under ``/v1``: what each reads, what it answers.

Every POST body is read by :mod:`contiplan.service.bodies` (strict JSON, the request's model,
then the scenario's own schema) in this process, so that bad input is answered 422 without a
worker; the work itself goes to the pool (:mod:`contiplan.service.pool`). The pydantic models
of the answers here describe them in the OpenAPI document; the answers themselves are the
JSON the workers wrote.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any, TypeVar

from fastapi import APIRouter, Request, WebSocket
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel, ConfigDict, Field, create_model

from contiplan.planning.report import plan_schema
from contiplan.service import jobs
from contiplan.service.bodies import (
    AnglesBody,
    IkBody,
    PlanBody,
    SceneBody,
    Target,
    parse_json,
    validate,
)
from contiplan.service.jobs import Answer, Job
from contiplan.service.metrics import CONTENT_TYPE
from contiplan.service.scenes import Resolved

if TYPE_CHECKING:
    from contiplan.service.app import Service

#: Bodies larger than this [bytes] are read in a thread, so that the event loop keeps
#: answering the others meanwhile.
LARGE_BODY = 256 * 1024
#: The longest [s] a scene's preparation (its grids) may take.
PREPARE_DEADLINE = 600.0

B = TypeVar("B", bound=Target)


class ErrorAnswer(BaseModel):
    error: str = Field(description="What is wrong; a bad field's message names it and its value.")
    field: str | None = Field(default=None, description="The field at fault, when there is one.")


class HealthAnswer(BaseModel):
    status: str = Field(description='"ok"')


class ReadyAnswer(BaseModel):
    status: str = Field(description='"ready", or "warming up" (503)')
    workers: int = Field(description="Worker processes configured.")
    warm: int = Field(description="Workers warm (compiled code loaded).")


class TrajectoryAnswer(BaseModel):
    model_config = ConfigDict(extra="allow")
    t: list[float] = Field(description="Times [s].")
    angles: list[list[float]] = Field(description="Configurations [rad].")
    cable_length_changes: list[list[float]] = Field(description="Cable changes [mm].")
    tip: list[list[float]] = Field(description="Tip positions [mm].")


class _PlanHead(BaseModel):
    """What a plan answer holds besides the plan's report."""

    model_config = ConfigDict(extra="allow")
    planner: str
    seed: int
    iterations: int
    planning_time_s: float = Field(description="Wall time of planning alone [s].")
    waypoints: list[list[float]] = Field(description="The planner's path [rad].")
    trajectory: TrajectoryAnswer


def _report_field(kind: Any, doc: str) -> Any:
    """A report's key as a field: required, but for those only some plans have (null)."""
    optional = kind == dict[str, float] | None
    return (kind, Field(default=None, description=doc) if optional else Field(description=doc))


#: Exactly what ``contiplan plan --json`` prints (more keys than these): the plan's report
#: (its fields and descriptions from :class:`contiplan.planning.report.PlanReport`) and the rest.
PlanAnswer = create_model(
    "PlanAnswer",
    __base__=_PlanHead,
    __doc__="Exactly what ``contiplan plan --json`` prints (more keys than these).",
    **{key: _report_field(kind, doc) for key, (kind, doc) in plan_schema().items()},
)


class FkAnswer(BaseModel):
    results: list[dict[str, Any]] = Field(
        description="Per configuration, what `contiplan fk --json` prints: tip, "
        "disk_centers, cable_length_changes, clearance_mm, angles, within_limits, free, ..."
    )


class ClearanceAnswer(BaseModel):
    clearance_mm: list[float | None] = Field(description="Per configuration [mm]; null: none.")
    free: list[bool | None] = Field(description="Clearance > 0 (null without obstacles).")
    within_limits: list[bool] = Field(description="Inside the joint limits.")


class IkAnswer(BaseModel):
    """What ``contiplan ik --json`` prints."""

    model_config = ConfigDict(extra="allow")
    status: str
    reason: str
    angles: list[float]
    tip: list[float]
    tip_error_mm: float
    clearance_mm: float | None
    iterations: int
    time_s: float


class SceneAnswer(BaseModel):
    scene: str = Field(description="The scene's id, for the other endpoints' 'scene' field.")


#: Request and answer models of the OpenAPI document, by name.
MODELS: dict[str, type[BaseModel]] = {
    m.__name__: m
    for m in (
        PlanBody,
        AnglesBody,
        IkBody,
        SceneBody,
        ErrorAnswer,
        HealthAnswer,
        ReadyAnswer,
        PlanAnswer,
        FkAnswer,
        ClearanceAnswer,
        IkAnswer,
        SceneAnswer,
    )
}


def _body(model: type[BaseModel]) -> dict[str, Any]:
    ref = {"$ref": f"#/components/schemas/{model.__name__}"}
    return {"requestBody": {"required": True, "content": {"application/json": {"schema": ref}}}}


def _errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    words = {
        401: "Missing or wrong bearer token.",
        404: "No such scene.",
        413: "Body over the size limit.",
        422: "Bad input: the field and the value.",
        500: "The worker failed (the reason is given; it was replaced).",
        503: "Queue full (see Retry-After), or not warm yet.",
    }
    return {c: {"model": ErrorAnswer, "description": words[c]} for c in (401, *codes)}


router = APIRouter(prefix="/v1")


def service_of(request: Request | WebSocket) -> Service:
    return request.app.state.service


@router.get("/health", response_model=HealthAnswer, responses=_errors())
async def health() -> dict[str, str]:
    """The service answers."""
    return {"status": "ok"}


@router.get("/ready", response_model=ReadyAnswer, responses=_errors(503))
async def ready(request: Request) -> JSONResponse:
    """200 once a worker has its compiled code loaded (warm), 503 before."""
    pool = service_of(request).pool
    warm = pool.ready
    body = {
        "status": "ready" if warm else "warming up",
        "workers": pool.size,
        "warm": pool.warm_workers,
    }
    headers = {} if warm else {"Retry-After": "1"}
    return JSONResponse(body, status_code=200 if warm else 503, headers=headers)


@router.get("/metrics", response_class=Response, responses=_errors())
async def metrics(request: Request) -> Response:
    """Prometheus' text format: requests, latency histogram, errors, queue, workers."""
    return Response(service_of(request).metrics.text(), media_type=CONTENT_TYPE)


@router.post(
    "/plan",
    response_model=PlanAnswer,
    openapi_extra=_body(PlanBody),
    responses=_errors(404, 413, 422, 500, 503),
)
async def plan(request: Request) -> Response:
    """Plan: the answer is exactly `contiplan plan --json`'s (200 also when not reached)."""
    return await _work(
        request,
        PlanBody,
        "plan",
        lambda b: {"planner": b.planner, "seed": b.seed, "options": b.options, "margin": b.margin},
    )


@router.post(
    "/fk",
    response_model=FkAnswer,
    openapi_extra=_body(AnglesBody),
    responses=_errors(404, 413, 422, 500, 503),
)
async def fk(request: Request) -> Response:
    """Forward kinematics of a batch of configurations."""
    return await _work(request, AnglesBody, "fk", lambda b: {"angles": b.angles})


@router.post(
    "/clearance",
    response_model=ClearanceAnswer,
    openapi_extra=_body(AnglesBody),
    responses=_errors(404, 413, 422, 500, 503),
)
async def clearance(request: Request) -> Response:
    """Clearance of a batch of configurations."""
    return await _work(request, AnglesBody, "clearance", lambda b: {"angles": b.angles})


@router.post(
    "/ik",
    response_model=IkAnswer,
    openapi_extra=_body(IkBody),
    responses=_errors(404, 413, 422, 500, 503),
)
async def ik(request: Request) -> Response:
    """A free configuration with the tip at the goal: `contiplan ik --json`'s answer."""
    return await _work(request, IkBody, "ik", lambda b: {"seed": b.seed, "tolerance": b.tolerance})


@router.post(
    "/scenes",
    status_code=201,
    response_model=SceneAnswer,
    openapi_extra=_body(SceneBody),
    responses=_errors(413, 422, 500, 503),
)
async def scenes(request: Request) -> Response:
    """Keep a scenario and its files; its derived data (grids) is built before the answer."""
    service = service_of(request)
    raw = await request.body()

    def prepare() -> tuple[str, Job]:
        body = validate(SceneBody, parse_json(raw, service.config.limits.max_depth))
        ident = service.store.put(body.scenario, body.files)
        try:
            resolved = service.store.resolve(Target(scene=ident))
            job = jobs.check(
                Job("prepare", resolved.document, resolved.names),
                service.config.limits,
                service.config.time_limit,
            )
        except Exception:
            service.store.forget(ident)
            raise
        return ident, job

    ident, job = await _off_loop(raw, prepare)
    answer = await _until_gone(request, service.pool.submit(job, ident, PREPARE_DEADLINE))
    if answer.status != 200:
        service.store.forget(ident)
        return _answer(answer)
    return JSONResponse({"scene": ident}, status_code=201)


@router.websocket("/dynamic")
async def dynamic(websocket: WebSocket) -> None:
    """The online loop: observations and the robot's state in, the next command out."""
    from contiplan.service.dynamic import serve_session

    await serve_session(websocket, service_of(websocket))


async def _work(
    request: Request, model: type[B], kind: str, params: Callable[[B], dict[str, Any]]
) -> Response:
    service = service_of(request)
    raw = await request.body()

    def prepare() -> tuple[Resolved, Job]:
        body = validate(model, parse_json(raw, service.config.limits.max_depth))
        resolved = service.store.resolve(body)
        job = Job(kind, resolved.document, resolved.names, params(body))
        return resolved, jobs.check(job, service.config.limits, service.config.time_limit)

    resolved, job = await _off_loop(raw, prepare)
    deadline = jobs.deadline(job, service.config.time_limit)
    key = f"{kind}:{resolved.key}:{job.params.get('planner')}"
    return _answer(await _until_gone(request, service.pool.submit(job, key, deadline)))


T = TypeVar("T")


async def _off_loop(raw: bytes, work: Callable[[], T]) -> T:
    """Run ``work`` here for a small body, in a thread for a large one."""
    if len(raw) > LARGE_BODY:
        return await asyncio.to_thread(work)
    return work()


class ClientGone(Exception):
    """The client closed the connection before its answer was ready."""


async def _until_gone(request: Request, work: Awaitable[Answer]) -> Answer:
    """The answer of ``work``; if the client goes away first, ``work`` is cancelled (its
    request dropped from the queue, or its worker stopped) and ClientGone raised."""
    task = asyncio.ensure_future(work)
    gone = asyncio.ensure_future(_disconnect(request))
    try:
        await asyncio.wait({task, gone}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        if not task.done():
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
            gone.cancel()
            raise ClientGone
        gone.cancel()
    return task.result()


async def _disconnect(request: Request) -> None:
    while (await request.receive())["type"] != "http.disconnect":
        pass


def _answer(answer: Answer) -> Response:
    """The worker's answer, with the time it waited and computed in ``Server-Timing`` [ms]."""
    timing = f"queue;dur={answer.waited * 1e3:.3f}, compute;dur={answer.seconds * 1e3:.3f}"
    return Response(
        answer.body,
        status_code=answer.status,
        media_type="application/json",
        headers={"Server-Timing": timing},
    )
