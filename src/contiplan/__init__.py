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
from contiplan.robot.kinematics import Robot, disk_centers, disk_frames, segment_transform, tip
from contiplan.scene.obstacles import Obstacle, Scene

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
