"""The robot: its geometry, forward kinematics, body and cables.

- :mod:`~contiplan.robot.kinematics`: :class:`Robot` and batched forward kinematics.
- :mod:`~contiplan.robot.backbone`: the curve along the body's axis, distances to it.
- :mod:`~contiplan.robot.cables`: cable holes and cable-length changes.
- :mod:`~contiplan.robot.shaft`: the insertion stage's shaft and how far it may push.
"""
