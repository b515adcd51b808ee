"""Calibration: identify a robot's geometry and physics from its measured tip.

A tracker records the tip while the robot runs a slow excitation (:mod:`.excitation`); the
measurement files (:mod:`.measurements`) hold the commands as sent and the tips measured.
The physics model's quasi-static prediction (:mod:`.chain`, :mod:`.drive`,
:mod:`.prediction`) for the same commands is fitted to them by robust least squares
(:mod:`.fit`, its standard errors from :mod:`.uncertainty`) over the parameters of
:mod:`.parameters`; the result is a scenario of the
same format (``contiplan calibrate``). :mod:`.synthetic` makes robots that differ from
their files, and measures them, for the demo, the benchmark and the tests.

For a real robot's recording, :mod:`.arc_model` is a lighter model fitted in seconds
(:mod:`.arc_fit`): constant-curvature segments bent by their cables' tensions
(:mod:`.arc_statics`), with friction, the base's pose and a marker off the last disk.
"""
