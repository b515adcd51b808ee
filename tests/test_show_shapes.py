"""`contiplan show` and `contiplan fk` with obstacle shapes (SPEC §13): every shape listed
with its dimensions (and its file's size), and the clearances the planners see, checked
against closed forms and exact triangle distances."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from click.testing import CliRunner

from contiplan.cli import main
from contiplan.io.scenario_files import load_scenario, scenario_to_dict
from contiplan.planning.problem import Problem
from contiplan.robot.backbone import backbone_samples
from contiplan.robot.kinematics import disk_centers
from contiplan.scene.examples import vessel_mesh
from contiplan.scene.meshes import EXACT_WITHIN, Mesh, triangle_distances
from contiplan.scene.obstacles import Scene
from contiplan.scene.sdf_grids import COARSE
from contiplan.scene.shape_files import save_mesh
from contiplan.scene.shapes import SHAPE_STEP

CAPSULE = {"shape": "capsule", "a": [100.0, -50.0, 300.0], "b": [100.0, 50.0, 300.0],
           "radius": 10.0}  # fmt: skip
BOX = {"shape": "box", "center": [0.0, 120.0, 250.0], "half_extents": [40.0, 10.0, 80.0],
       "rotation": [1.0, 0.0, 0.0, 0.0]}  # fmt: skip
# the vessel at a coarse grid (a quick Problem); its start clearance is what the kernels say
MESH = {"shape": "mesh", "file": "vessel.stl", "resolution": 4.0}
POINTS = {"shape": "points", "file": "cloud.npy", "radius": 2.0}
#: How far below the exact clearance [mm] the planners' bound may be: the body is sampled
#: every SHAPE_STEP along its arcs (half of it); a mesh is looked up in grids of its distance
#: clamped to a band, the coarse one COARSE times the resolution (4 mm here) with the band
#: COARSE_BAND, whose error is SdfGrid's g sqrt(3) / 2 plus the surface sampling's
#: resolution / 4 and float32. Beyond the band the bound saturates at the band less that.
SAMPLING = SHAPE_STEP / 2
GRID_ERROR = COARSE * 4.0 * 3**0.5 / 2 + 4.0 / 4 + 1e-4


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    folder = tmp_path_factory.mktemp("shapes")
    save_mesh(vessel_mesh(around=24, along=40), folder / "vessel.stl")
    angle = np.linspace(0.0, 2.0 * np.pi, 500, endpoint=False)
    cloud = np.column_stack([-200.0 + 30.0 * np.cos(angle), -150.0 + 30.0 * np.sin(angle),
                             np.full(500, 200.0)])  # fmt: skip
    np.save(folder / "cloud.npy", cloud)
    doc = scenario_to_dict(load_scenario("paper-single"))
    doc["obstacles"] = [*doc["obstacles"], CAPSULE, BOX, MESH, POINTS]
    path = folder / "shapes.json"
    path.write_text(json.dumps(doc))
    return path


def body_clearance(robot, q, distance):
    """min over a dense sampling of the backbone of distance(points) - d [mm]: at most
    DENSE above the exact clearance (the samples are 0.5 mm apart)."""
    return float(distance(backbone_samples(robot, q, per_piece=100)).min()) - robot.body_radius


DENSE = 0.25


def capsule_distance(points):
    a, b = np.array(CAPSULE["a"]), np.array(CAPSULE["b"])
    s = np.clip((points - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    return np.linalg.norm(points - (a + s[:, None] * (b - a)), axis=1) - CAPSULE["radius"]


def box_distance(points):
    q = np.abs(points - BOX["center"]) - BOX["half_extents"]
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def test_show_lists_every_shape_with_its_size_and_clearances(scenario_file):
    result = invoke("show", scenario_file)
    assert result.exit_code == 0, result.output
    text = result.stdout
    for expected in (
        "1: centre [150, 0, 490] mm, radius 20 mm",
        "2: capsule from [100, -50, 300] to [100, 50, 300] mm, radius 10 mm (length 100 mm)",
        "3: box centre [0, 120, 250] mm, half extents [40, 10, 80] mm",
    ):
        assert expected in text, expected
    # the files as the scenario names them, with their sizes
    assert re.search(r"4: mesh \S*vessel\.stl: 1,920 triangles, 962 vertices, signed, within", text)
    assert re.search(r"5: points \S*cloud\.npy: 500 points, radius 2 mm, within "
                     r"\[-232, -182, 198\] to \[-168, -118, 202\] mm", text)  # fmt: skip
    scenario = load_scenario(str(scenario_file))
    robot, start, goal = scenario.robot, np.zeros(4), np.array(scenario.goal.angles)
    reported = {
        int(number): (float(a), float(b))
        for number, a, b in re.findall(
            r"(\d): .*\n\s+clearance of start (-?[\d.]+) mm, goal (-?[\d.]+) mm \(the "
            r"body's distance to it\)",
            text,
        )
    }
    assert sorted(reported) == [2, 3, 4, 5]
    # a lower bound within the sampling (and a mesh's grid) of the exact clearance: closed
    # forms (the straight backbone passes 100 mm from the capsule's axis, 110 mm from the
    # box's face), exact triangle distances
    (mesh,) = [s for s in scenario.scene.shapes if s.shape == "mesh"]
    exact = {
        2: (100.0 - 10.0 - 30.0, body_clearance(robot, goal, capsule_distance)),
        3: (120.0 - 10.0 - 30.0, body_clearance(robot, goal, box_distance)),
        4: tuple(body_clearance(robot, q, lambda p: triangle_distances(p, mesh.triangles))
                 for q in (start, goal)),
    }  # fmt: skip
    for number, pair in exact.items():
        for want, shown in zip(pair, reported[number], strict=True):
            # the body's true distance: to 0.01 mm for closed forms, 0.05 mm near a mesh and
            # within its far accuracy beyond EXACT_WITHIN; the dense samples are DENSE off
            if number == 4 and want > EXACT_WITHIN:
                tolerance = Mesh.far_accuracy
            else:
                tolerance = 0.05 if number == 4 else 0.01
            assert abs(shown - want) <= tolerance + DENSE + 1e-3, (number, want, shown)
    # the start's overall clearance is the planners' (its nearest obstacle: the vessel)
    overall = Problem.from_scenario(scenario).clearance(start)
    assert overall == pytest.approx(min(v[0] for v in reported.values()), abs=1e-3)
    assert f"start      [0, 0, 0, 0] rad: free, clearance {overall:.3f} mm" in text


@pytest.mark.parametrize("q", [[0.0, 0.0, 0.0, 0.0], [0.9, 1.2, 0.5, 0.3], [0.4, 0.0, 0.6, 0.0]])
def test_fk_clearance_is_the_problems_with_its_shapes(scenario_file, q):
    result = invoke("fk", scenario_file, "--angles", ",".join(map(str, q)), "--json")
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    scenario = load_scenario(str(scenario_file))
    assert out["clearance_mm"] == pytest.approx(Problem.from_scenario(scenario).clearance(q),
                                                abs=1e-9)  # fmt: skip
    assert out["free"] == (out["clearance_mm"] > 0)
    # the shapes count: the spheres alone are farther off
    spheres = Scene(scenario.scene.obstacles)
    assert out["clearance_mm"] < float(spheres.clearance(scenario.robot, q)) - 1.0
    # the disk centres: exact distances to the sphere, capsule, box and mesh, the cloud's
    # balls; the reported value is the planners' bound, within the grids' error
    robot, (mesh, cloud) = scenario.robot, scenario.scene.shapes[2:]
    centres = disk_centers(robot, q)
    sphere = np.linalg.norm(centres - [150.0, 0.0, 490.0], axis=1) - 20.0
    gaps = np.concatenate([
        sphere, capsule_distance(centres), box_distance(centres),
        triangle_distances(centres, mesh.triangles), cloud.signed_distance(centres),
    ]) - robot.body_radius  # fmt: skip
    assert gaps.min() - GRID_ERROR - 1e-6 <= out["clearance_disks_mm"] <= gaps.min() + 1e-6
