"""The planning service behind ``contiplan serve``: HTTP/JSON and a WebSocket, warm workers.

One module, one job:

- :mod:`~contiplan.service.config`: the service's settings and the limits it holds requests to;
- :mod:`~contiplan.service.auth`: loopback by default, the bearer token otherwise;
- :mod:`~contiplan.service.bodies`: request bodies read and validated (strict JSON, the
  scenario schema), every problem an :class:`~contiplan.errors.InputError`;
- :mod:`~contiplan.service.scenes`: uploaded scenes and their mesh and cloud files;
- :mod:`~contiplan.service.jobs`: what a worker computes (plan, fk, ik, clearance), answered as
  the command line's JSON;
- :mod:`~contiplan.service.children`, :mod:`~contiplan.service.worker`,
  :mod:`~contiplan.service.pool`: worker processes, their loop, and the pool that queues,
  schedules, cancels and replaces them;
- :mod:`~contiplan.service.metrics`: Prometheus counters and histograms;
- :mod:`~contiplan.service.dynamic`: the online loop (``/v1/dynamic``) in a process of its own;
- :mod:`~contiplan.service.routes`, :mod:`~contiplan.service.app`: the endpoints and the
  application; :mod:`~contiplan.service.server`: uvicorn, signals, draining.

Nothing here is imported by ``import contiplan``; FastAPI and uvicorn are imported only by
the modules that need them.
"""
