"""contiplan: collision-free motion planning for cable-driven continuum robots.

BAS-APF (Ding et al., Robotica 2024) and peers, with forward kinematics, cable lengths, a
spacer-disk collision model, smoothing, tracking and controller output. Units are millimetres
and radians everywhere.

Example::

    import contiplan
    scenario = contiplan.load_scenario("paper-single")
    q = [0.4, 0.0, 0.6, 0.0]
    print(contiplan.tip(scenario.robot, q), scenario.scene.clearance(scenario.robot, q))
"""

# ruff: noqa: E402  (Ctrl-C is made clean before the package's own imports)

import os as _os
import signal as _signal
import sys as _sys
import threading as _threading
from typing import TYPE_CHECKING


def _interrupted_early(signum: int, frame: object) -> None:
    """Ctrl-C while the ``contiplan`` command is still importing: nothing is being written
    yet, so say so and end (``contiplan.cli.interrupts`` takes over once it is loaded)."""
    _os.write(2, b"contiplan: interrupted\n")
    _os._exit(130)


def _command_line() -> bool:
    # The test of contiplan.cli.interrupts.is_command_line, repeated because the package
    # must not import its command line.
    if _os.path.basename(_sys.argv[0] if _sys.argv else "") in ("contiplan", "contiplan.exe"):
        return True
    argv = list(getattr(_sys, "orig_argv", ()))
    return "-mcontiplan" in argv or any(
        a == "-m" and b == "contiplan" for a, b in zip(argv, argv[1:], strict=False)
    )


if _command_line() and _threading.current_thread() is _threading.main_thread():
    _signal.signal(_signal.SIGINT, _interrupted_early)

if TYPE_CHECKING:  # the names below, for type checkers and editors; imported on first use
    from contiplan.errors import ContiplanError, InputError, ScenarioNotFound
    from contiplan.io.scenario import Goal, Scenario, Tracking
    from contiplan.io.scenario_files import (
        builtin_names,
        load_scenario,
        save_scenario,
        scenario_from_dict,
    )
    from contiplan.planning.potential import PotentialField
    from contiplan.robot.cables import cable_length_changes, hole_positions
    from contiplan.robot.kinematics import (
        Robot,
        disk_centers,
        disk_frames,
        segment_transform,
        tip,
    )
    from contiplan.scene.obstacles import Obstacle, Scene

#: Where each public name lives: ``import contiplan`` stays light (the command line's
#: ``--help`` must not wait for numpy, scipy and numba) and each name is imported on first use.
_HOMES = {
    "contiplan.errors": ("ContiplanError", "InputError", "ScenarioNotFound"),
    "contiplan.io.scenario": ("Goal", "Scenario", "Tracking"),
    "contiplan.io.scenario_files": (
        "builtin_names",
        "load_scenario",
        "save_scenario",
        "scenario_from_dict",
    ),  # fmt: skip
    "contiplan.planning.potential": ("PotentialField",),
    "contiplan.robot.cables": ("cable_length_changes", "hole_positions"),
    "contiplan.robot.kinematics": (
        "Robot",
        "disk_centers",
        "disk_frames",
        "segment_transform",
        "tip",
    ),  # fmt: skip
    "contiplan.scene.obstacles": ("Obstacle", "Scene"),
}
_HOME_OF = {name: module for module, names in _HOMES.items() for name in names}


def __getattr__(name: str) -> object:
    module = _HOME_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'contiplan' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


__all__ = [
    "ContiplanError",
    "Goal",
    "InputError",
    "Obstacle",
    "PotentialField",
    "Robot",
    "Scenario",
    "ScenarioNotFound",
    "Scene",
    "Tracking",
    "builtin_names",
    "cable_length_changes",
    "disk_centers",
    "disk_frames",
    "hole_positions",
    "load_scenario",
    "save_scenario",
    "scenario_from_dict",
    "segment_transform",
    "tip",
]
