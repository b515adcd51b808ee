"""The planners, by name. Each has a frozen options dataclass and ``plan(problem, options,
rng) -> PlanResult``."""

from __future__ import annotations

from contiplan.errors import InputError
from contiplan.planning.planners import (
    apf_traverse,
    bas_apf,
    follow_the_leader,
    ompl_adapter,
    rrt_connect,
)
from contiplan.planning.planners.base import PlannerSpec

PLANNERS: dict[str, PlannerSpec] = {
    spec.name: spec
    for spec in (
        PlannerSpec(
            "bas-apf",
            "BAS-APF, default mode: reaches the goal",
            bas_apf.BasApfOptions,
            bas_apf.plan,
            warm=bas_apf.warm,
        ),
        PlannerSpec(
            "bas-apf-paper",
            "BAS-APF as the paper prints it (eq. 13-19, trap rule)",
            bas_apf.BasApfOptions,
            bas_apf.plan,
            # the antenna of the earlier default, which the paper's figures were made with
            {"mode": "paper", "step0": 0.2},
        ),
        PlannerSpec(
            "apf-traverse",
            "APF by traversal of the coordinate neighbours (Fig. 6)",
            apf_traverse.TraverseOptions,
            apf_traverse.plan,
        ),
        PlannerSpec(
            "rrt-connect",
            "RRT-Connect to the goal configuration (goal.angles): sampling peer",
            rrt_connect.RrtConnectOptions,
            rrt_connect.plan,
        ),
        PlannerSpec(
            "follow-the-leader",
            "insertion and bending together, the body on the tip's trace",
            follow_the_leader.FollowOptions,
            follow_the_leader.plan,
            shortcut=False,
        ),
        # OMPL's planners (optional package, imported when they run): goal from contiplan's
        # IK, contiplan's certified motion check
        *(
            PlannerSpec(
                options.name,
                f"OMPL's {options.ompl_class} to an IK goal (needs the 'ompl' package)",
                options,
                ompl_adapter.plan,
                warm=ompl_adapter.warm,
            )
            for options in ompl_adapter.OPTIONS
        ),
    )
}


def get_planner(name: str) -> PlannerSpec:
    """The planner called ``name``; InputError listing the valid names otherwise."""
    try:
        return PLANNERS[name]
    except KeyError:
        valid = ", ".join(PLANNERS)
        raise InputError("planner", name, f"unknown planner (planners: {valid})") from None
