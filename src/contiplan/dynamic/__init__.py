"""Planning among moving obstacles, in closed loop.

- :mod:`~contiplan.dynamic.spacetime_check`: certified checks of timed motions.
- :mod:`~contiplan.dynamic.timed_path`: timed paths, straight between knots.
- :mod:`~contiplan.dynamic.replanner`: keep, repair or replan the motion every tick.
- :mod:`~contiplan.dynamic.observations`: observed obstacle positions: the message format,
  its parsing, the drop kinds.
- :mod:`~contiplan.dynamic.feeds`: feeds of observations: UDP, recordings, stdin.
- :mod:`~contiplan.dynamic.tracker`: the latest observation of each obstacle, predicted.
- :mod:`~contiplan.dynamic.closed_loop`: the observe-plan-execute loop.
"""
