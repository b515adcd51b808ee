"""The service as an ASGI application: FastAPI's routing and OpenAPI document around the
endpoints of :mod:`contiplan.service.routes`, wrapped in the middleware that counts (metrics),
admits (the bearer token) and bounds (the body's size) every request, in that order.

Why FastAPI on uvicorn: the request and answer models are pydantic models, as the scenario
schema already is, and FastAPI writes the OpenAPI document from them; uvicorn is the
reference ASGI server (HTTP/1.1 with keep-alive, WebSockets, a graceful shutdown that
finishes the requests in flight). Both are widely used and maintained.

Errors are answered as ``{"error": "..."}`` with the status of their kind: bad input 422, an
unknown scene 404, a full queue 503 (with ``Retry-After``), a failed worker 500; never a
traceback.
"""

from __future__ import annotations

import contextlib
import sys
import tempfile
import traceback
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.openapi.utils import get_openapi
from fastapi.responses import Response
from pydantic import BaseModel
from starlette.exceptions import HTTPException

from contiplan.errors import ContiplanError, InputError
from contiplan.io.schema import ScenarioDocument
from contiplan.service import jobs
from contiplan.service.auth import BearerAuth
from contiplan.service.bodies import BodyLimit, BodyTooLarge
from contiplan.service.config import ServiceConfig
from contiplan.service.http import App, error_body
from contiplan.service.metrics import Metrics, MetricsMiddleware
from contiplan.service.pool import QueueFull, WorkerFailed, WorkerPool
from contiplan.service.routes import MODELS, ClientGone, router
from contiplan.service.scenes import SceneNotFound, SceneStore

DESCRIPTION = """Collision-free motion planning for cable-driven continuum robots, as a
service: the answers are the JSON of contiplan's command line (`plan --json`, `fk --json`,
`ik --json`). Units are millimetres and radians. Errors are `{"error": "..."}`; bad input is
422 with a message naming the field and the value."""


@dataclass
class Service:
    """What the endpoints share: the settings, the workers, the scenes, the metrics."""

    config: ServiceConfig
    pool: WorkerPool
    store: SceneStore
    metrics: Metrics = field(init=False)
    #: Online-loop sessions open now.
    sessions: int = 0

    def state(self) -> dict[str, Any]:
        return {**self.pool.stats(), "scenes": len(self.store), "sessions": self.sessions}


def create_app(config: ServiceConfig, store_dir: Path | None = None) -> tuple[App, Service]:
    """The ASGI application of a service and its shared state; the workers start with the
    application (its lifespan) and stop, after the requests in flight, with it."""
    root = (
        Path(store_dir)
        if store_dir is not None
        else Path(tempfile.mkdtemp(prefix="contiplan-serve-"))
    )
    service = Service(
        config,
        WorkerPool(config.workers, config.queue, config.warm),
        SceneStore(root, config.data_dir, config.limits),
    )

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        await service.pool.start()
        # what checking a request imports (the planners' options), before the first one
        jobs.check(jobs.Job("plan", _warm_document()), config.limits, config.time_limit)
        try:
            yield
        finally:
            await service.pool.close()
            service.store.clear()

    api = FastAPI(
        title="contiplan planning service",
        version=_version(),
        description=DESCRIPTION,
        lifespan=lifespan,
        docs_url=None,
        redoc_url=None,
    )
    api.state.service = service
    api.include_router(router)
    paths = {getattr(route, "path", "") for route in [*router.routes, *api.routes]}
    service.metrics = Metrics(paths, service.state)
    _handlers(api)
    api.openapi = lambda: _openapi(api)  # type: ignore[method-assign]
    app: App = MetricsMiddleware(
        BearerAuth(BodyLimit(api, config.max_body), config.token), service.metrics
    )
    return app, service


def _handlers(api: FastAPI) -> None:
    def answer(
        status: int, message: str, field: str | None = None, headers: dict[str, str] | None = None
    ) -> Response:
        return Response(
            error_body(message, field),
            status_code=status,
            media_type="application/json",
            headers=headers,
        )

    @api.exception_handler(InputError)
    async def bad_input(request: Request, exc: InputError) -> Response:
        return answer(422, str(exc), exc.field)

    @api.exception_handler(SceneNotFound)
    async def no_scene(request: Request, exc: SceneNotFound) -> Response:
        return answer(404, str(exc), "scene")

    @api.exception_handler(ContiplanError)
    async def other_input(request: Request, exc: ContiplanError) -> Response:
        return answer(422, str(exc))

    @api.exception_handler(QueueFull)
    async def full(request: Request, exc: QueueFull) -> Response:
        return answer(503, str(exc), headers={"Retry-After": str(exc.retry_after)})

    @api.exception_handler(WorkerFailed)
    async def failed(request: Request, exc: WorkerFailed) -> Response:
        return answer(500, str(exc))

    @api.exception_handler(BodyTooLarge)
    async def too_large(request: Request, exc: BodyTooLarge) -> Response:
        return answer(413, str(exc), headers={"Connection": "close"})

    @api.exception_handler(ClientGone)
    async def gone(request: Request, exc: ClientGone) -> Response:
        return Response(status_code=499)  # nobody reads it; the metrics count it

    @api.exception_handler(HTTPException)
    async def http(request: Request, exc: HTTPException) -> Response:
        headers = dict(exc.headers) if exc.headers else None
        return answer(exc.status_code, str(exc.detail), headers=headers)

    @api.exception_handler(Exception)
    async def bug(request: Request, exc: Exception) -> Response:
        traceback.print_exception(exc, file=sys.stderr)
        return answer(500, f"internal error ({type(exc).__name__}); see the service's log")


def _openapi(api: FastAPI) -> dict[str, Any]:
    """FastAPI's document, with the request bodies' schemas (read by the endpoints
    themselves, so FastAPI does not see them) and the scenario's schema."""
    if api.openapi_schema:
        return api.openapi_schema
    doc = get_openapi(
        title=api.title, version=api.version, description=api.description, routes=api.routes
    )
    schemas = doc.setdefault("components", {}).setdefault("schemas", {})
    template = "#/components/schemas/{model}"
    models: dict[str, type[BaseModel]] = {**MODELS, "ScenarioDocument": ScenarioDocument}
    for name, model in models.items():
        schema = model.model_json_schema(ref_template=template)
        schemas.update(schema.pop("$defs", {}))
        scenario = schema.get("properties", {}).get("scenario")
        if scenario is not None:
            scenario["anyOf"][0] = {"$ref": template.format(model="ScenarioDocument")}
        schemas[name] = schema
    api.openapi_schema = doc
    return doc


def _warm_document() -> dict[str, Any]:
    from contiplan.io.scenario_files import load_scenario, scenario_to_dict

    return scenario_to_dict(load_scenario(jobs.WARM_SCENARIO))


def _version() -> str:
    try:
        return version("contiplan")
    except PackageNotFoundError:
        return "0"
