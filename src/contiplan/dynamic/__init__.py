"""Planning among moving obstacles, in closed loop.

- :mod:`~contiplan.dynamic.spacetime_check`: certified checks of timed motions.
- :mod:`~contiplan.dynamic.timed_path`: timed paths, straight between knots.
- :mod:`~contiplan.dynamic.replanner`: keep, repair or replan the motion every tick.
- :mod:`~contiplan.dynamic.observation`: observed obstacle positions, feeds, tracking.
- :mod:`~contiplan.dynamic.closed_loop`: the observe-plan-execute loop.
"""
