"""Planning a motion: what a planner sees, the planners, and what turns a path into a
verified trajectory.

- :mod:`~contiplan.planning.problem`: the :class:`Problem` every planner takes.
- :mod:`~contiplan.planning.potential`: the artificial potential field.
- :mod:`~contiplan.planning.ik`: collision-aware inverse kinematics of the tip.
- :mod:`~contiplan.planning.planners`: BAS-APF and its peers, one module each.
- :mod:`~contiplan.planning.smoothing`: shortcut, smoothing and tracking, verified.
- :mod:`~contiplan.planning.trajectory`: timed joint-space motions (splines, blends).
- :mod:`~contiplan.planning.dense_check`: the independent, dense re-check of results.
- :mod:`~contiplan.planning.shape_deviation`: how far a body strays from its tip's trace.
"""
