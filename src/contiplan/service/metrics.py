"""The service's metrics, in Prometheus' text format (``GET /v1/metrics``).

Every HTTP request is counted by endpoint, method and status, and timed (a histogram of its
latency, from its first byte in to its last byte out); answers of 400 and above are also
counted as errors. The pool's state is read when the metrics are: requests waiting (the
queue's length), workers busy and warm, and worker events (crashes, cancellations, overruns,
requests refused because the queue was full).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

from prometheus_client import (
    CollectorRegistry,
    Counter,
    Histogram,
    disable_created_metrics,
    generate_latest,
)
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector

from contiplan.service.http import App, Message, Receive, Scope, Send

disable_created_metrics()  # the *_created series: noise for a service's few counters

#: The content type of the text format.
CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"
#: Latency buckets [s]: from a millisecond to a minute.
BUCKETS = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 30.0, 60.0)


class Metrics:
    """The registry of one service; ``state`` returns the pool's and the sessions' numbers
    (see :meth:`contiplan.service.pool.WorkerPool.stats`)."""

    def __init__(self, endpoints: set[str], state: Callable[[], dict[str, Any]]) -> None:
        self.endpoints = endpoints
        self.registry = CollectorRegistry()
        labels = ("endpoint", "method", "status")
        self.requests = Counter(
            "contiplan_requests", "HTTP requests answered.", labels, registry=self.registry
        )
        self.errors = Counter(
            "contiplan_errors",
            "HTTP answers with a status of 400 or more.",
            labels,
            registry=self.registry,
        )
        self.latency = Histogram(
            "contiplan_request_duration_seconds",
            "Time from a request's arrival to its answer [s].",
            ("endpoint",),
            buckets=BUCKETS,
            registry=self.registry,
        )
        self.registry.register(_PoolCollector(state))

    def endpoint(self, path: str) -> str:
        """The endpoint label of a path (``other`` for paths the service does not have)."""
        return path if path in self.endpoints else "other"

    def observe(self, path: str, method: str, status: int, seconds: float) -> None:
        endpoint = self.endpoint(path)
        self.requests.labels(endpoint, method, str(status)).inc()
        if status >= 400:
            self.errors.labels(endpoint, method, str(status)).inc()
        self.latency.labels(endpoint).observe(seconds)

    def text(self) -> bytes:
        """Every metric, in the text format."""
        return generate_latest(self.registry)


class _PoolCollector(Collector):
    def __init__(self, state: Callable[[], dict[str, Any]]) -> None:
        self.state = state

    def collect(self) -> Iterator[Metric]:
        s = self.state()
        yield GaugeMetricFamily(
            "contiplan_queue_length", "Requests waiting for a worker.", value=s["waiting"]
        )
        workers = GaugeMetricFamily(
            "contiplan_workers", "Planning workers by state.", labels=["state"]
        )
        workers.add_metric(["configured"], s["workers"])
        workers.add_metric(["warm"], s["warm"])
        workers.add_metric(["busy"], s["busy"])
        yield workers
        events = CounterMetricFamily(
            "contiplan_worker_events",
            "Worker events: crashed, overran, cancelled, rejected (queue full), answered.",
            labels=["event"],
        )
        for name in ("answered", "crashed", "overran", "cancelled", "rejected"):
            events.add_metric([name], s["events"].get(name, 0))
        yield events
        yield GaugeMetricFamily("contiplan_scenes", "Scenes kept.", value=s.get("scenes", 0))
        yield GaugeMetricFamily(
            "contiplan_dynamic_sessions", "Online-loop sessions open.", value=s.get("sessions", 0)
        )


class MetricsMiddleware:
    """ASGI middleware that counts and times every HTTP request (outermost, so that refused
    requests, 401 and 413, count too)."""

    def __init__(self, app: App, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        status = 500

        async def tracked(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
            await send(message)

        try:
            await self.app(scope, receive, tracked)
        finally:
            self.metrics.observe(
                scope.get("path", ""),
                scope.get("method", ""),
                status,
                time.perf_counter() - started,
            )
