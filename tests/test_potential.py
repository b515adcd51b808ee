"""The potential field (SPEC §5) and its compiled twin (kernels)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from contiplan import PotentialField, disk_centers, tip
from contiplan.kernels.kernel import Kernel
from contiplan.kernels.refine import REFINE_TOLERANCE
from contiplan.robot.kinematics import Robot, motion_bound
from contiplan.scene.obstacles import Obstacle, Scene
from contiplan.scene.shapes import Box, Capsule, Tube
from tests.conftest import DOUBLE, PAPER_GOAL, PAPER_ROBOT, configurations, robots
from tests.test_scene import scenes


def test_continuous_attraction_is_continuous_with_continuous_slope():
    field = PotentialField(k_a=10, d_att=7.0)
    eps = 1e-7
    below, at, above = field.attractive([7 - eps, 7.0, 7 + eps])
    assert below == pytest.approx(at, abs=1e-4) and above == pytest.approx(at, abs=1e-4)
    slope_in = (at - field.attractive(7 - 1e-4)) / 1e-4
    slope_out = (field.attractive(7 + 1e-4) - at) / 1e-4
    assert slope_in == pytest.approx(slope_out, rel=1e-3)


def test_paper_attraction_is_eq_10():
    field = PotentialField(k_a=10, d_att=5.0, attraction="paper")
    np.testing.assert_allclose(field.attractive([2.0, 5.0, 8.0]), [40.0, 250.0, 80.0])


def test_repulsion_is_eq_11():
    field = PotentialField(k_r=2.0, d_0=60.0)
    out = field.repulsive([40.0, 50.0, 55.0, 60.0, 70.0], 50.0)
    assert np.isinf(out[0]) and np.isinf(out[1])
    np.testing.assert_allclose(out[2:], [2 * (1 / 55 - 1 / 60), 0.0, 0.0])


def test_total_is_the_sum_over_disks_and_obstacles():
    field = PotentialField()
    q = np.array([0.4, 0.0, 0.6, 0.0])
    p = disk_centers(PAPER_ROBOT, q)
    rep = 0.0
    for o in DOUBLE.obstacles:
        for c in p:
            dist = math.dist(c, o.center)
            if dist <= 50:
                rep = math.inf
            elif dist <= 60:
                rep += 1 / dist - 1 / 60
    rho = np.linalg.norm(tip(PAPER_ROBOT, q) - PAPER_GOAL)
    expected = float(field.attractive(rho)) + rep
    assert field.potential(PAPER_ROBOT, DOUBLE, PAPER_GOAL, q) == pytest.approx(expected)


@given(st.data())
def test_kernel_equals_numpy(data):
    robot = data.draw(robots(max_segments=3))
    scene = data.draw(scenes())
    field = PotentialField(
        k_a=data.draw(st.floats(0.1, 20)),
        d_att=data.draw(st.floats(0.5, 50)),
        d_0=data.draw(st.floats(10, 200)),
        attraction=data.draw(st.sampled_from(["paper", "continuous"])),
    )
    target = np.array([data.draw(st.floats(-300, 300)) for _ in range(3)])
    q = data.draw(configurations(robot))
    kernel = Kernel.pack(robot, scene, field, target)
    u, rho, clear = kernel.evaluate(q)
    np.testing.assert_allclose(kernel.disk_centers(q), disk_centers(robot, q), atol=1e-9)
    assert rho == pytest.approx(np.linalg.norm(tip(robot, q) - target), abs=1e-9)
    expected_u = field.potential(robot, scene, target, q)
    if math.isinf(expected_u):
        assert math.isinf(u)
    else:
        assert u == pytest.approx(expected_u, rel=1e-9, abs=1e-9)
    expected_c = scene.clearance(robot, q)
    assert clear == pytest.approx(expected_c, abs=1e-9) or (
        math.isinf(clear) and math.isinf(expected_c)
    )


@given(st.data())
def test_kernel_motion_check_is_sound_and_complete(data):
    """The compiled check (adaptive samples) never calls a colliding motion free, calls free
    every motion that clears by more than the margin, and its lowest clearance is within
    resolution/2 of the true minimum."""
    robot = data.draw(robots(max_segments=3))
    scene = data.draw(scenes())
    a = data.draw(configurations(robot, special=False))
    b = data.draw(configurations(robot, special=False))
    resolution = 1.5
    kernel = Kernel.pack(robot, scene, PotentialField(), np.zeros(3))
    free, lowest = kernel.motion_check(a, b, resolution, stop_early=False)
    samples = 3001
    dense = np.asarray(scene.clearance(robot, a + np.linspace(0, 1, samples)[:, None] * (b - a)))
    if math.isinf(dense.min()):
        assert free and math.isinf(lowest)
        return
    slack = motion_bound(robot, a, b) / (samples - 1) / 2  # the dense grid's own blind spot
    true_min_low, true_min_high = dense.min() - slack, dense.min()
    if free:
        assert dense.min() > 0
    if true_min_low > resolution / 2:
        assert free
    assert lowest >= true_min_low - 1e-9  # a sampled value is never below the true minimum
    assert true_min_high >= lowest - resolution / 2 - 1e-9


@given(st.data())
def test_compiled_batch_equals_numpy(data):
    robot = data.draw(robots(max_segments=3))
    scene = data.draw(scenes())
    field = PotentialField()
    target = np.array([10.0, -20.0, 300.0])
    qs = np.array([data.draw(configurations(robot)) for _ in range(5)])
    out = Kernel.pack(robot, scene, field, target).evaluate_batch(qs)
    np.testing.assert_allclose(out[:, 1], np.linalg.norm(tip(robot, qs) - target, axis=1),
                               atol=1e-9)  # fmt: skip
    expected_u = np.asarray(field.potential(robot, scene, target, qs))
    finite = np.isfinite(expected_u)
    np.testing.assert_array_equal(np.isfinite(out[:, 0]), finite)
    np.testing.assert_allclose(out[finite, 0], expected_u[finite], rtol=1e-9, atol=1e-9)
    if scene.obstacles:
        np.testing.assert_allclose(out[:, 2], scene.clearance(robot, qs), atol=1e-9)


@st.composite
def shape_scenes(draw) -> Scene:
    """A few spheres and primitives (capsules, boxes; sometimes a tube around the origin's
    z axis) within reach of the random robots."""
    coordinate = st.floats(-300.0, 300.0)
    point = st.tuples(coordinate, coordinate, st.floats(0.0, 600.0))
    shapes: list = []
    for _ in range(draw(st.integers(0, 3))):
        kind = draw(st.sampled_from(["capsule", "box"]))
        if kind == "capsule":
            shapes.append(Capsule(draw(point), draw(point), draw(st.floats(1.0, 40.0))))
        else:
            axis = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(3)]) + [0.0, 0.0, 1e-3]
            angle = draw(st.floats(0.0, math.pi))
            rotation = (math.cos(angle / 2), *(math.sin(angle / 2) * axis / np.linalg.norm(axis)))
            half = tuple(draw(st.floats(1.0, 80.0)) for _ in range(3))
            shapes.append(Box(draw(point), half, rotation))
    if draw(st.booleans()):
        shapes.append(Tube(np.array([[0.0, 0.0, -100.0], [0.0, 0.0, 900.0]]),
                           draw(st.floats(60.0, 400.0))))  # fmt: skip
    spheres = [Obstacle(draw(point), draw(st.floats(1.0, 40.0)))
               for _ in range(draw(st.integers(0, 2)))]  # fmt: skip
    return Scene(spheres, shapes)


@given(st.data())
def test_the_numpy_potential_covers_shapes_and_self_collision_as_compiled(data):
    """Every shape the compiled potential knows, and self-collision, repel in the numpy
    reference alike (the same samples and lower bounds, summed the same way)."""
    robot = data.draw(robots(max_segments=4))
    if data.draw(st.booleans()):
        robot = dataclasses.replace(robot, self_collision=True)
    scene = data.draw(shape_scenes())
    field = PotentialField(d_0=data.draw(st.floats(10, 200)))
    target = np.array([100.0, -50.0, 300.0])
    q = data.draw(configurations(robot))
    u, _, _ = Kernel.pack(robot, scene, field, target).evaluate(q)
    expected = field.potential(robot, scene, target, q)
    if math.isinf(expected):
        assert math.isinf(u)
        return
    # A piece whose sampled gap shows no clearance is refined; the compiled refinement may
    # report its gap up to REFINE_TOLERANCE below the true one, so U lies between the
    # reference's with exact gaps and with those gaps that much lower (the same U when no
    # piece needed refining).
    exact = field._shape_repulsion(robot, scene, q)
    shifted = expected - exact + field._shape_repulsion(robot, scene, q, REFINE_TOLERANCE)
    # the two compute the samples' positions by different FK, equal but for the last bits,
    # which a repulsion 1/gap amplifies near contact
    assert u >= expected - (1e-6 * abs(expected) + 1e-9)
    assert u <= shifted + (1e-6 * abs(shifted) + 1e-9)


def test_self_collision_repels_a_body_of_radius_zero_too():
    """Three straight 4 mm segments, no body radius, no margin: the first and the third are
    4 mm apart, within d_0 = 10 mm, so both potentials add the first segment's repulsion
    from the third (its samples' bound: 5 mm from the third less their 2.5 mm of spacing).
    The compiled one used to read a self-collision limit of 0 as "no self-collision"."""
    robot = Robot((4.0, 4.0, 4.0), disks_per_segment=1, body_radius=0.0, cable_radius=0.0,
                  model="disk-chain", disk_half_spacing=2.0, self_collision=True)  # fmt: skip
    field = PotentialField(d_0=10.0)
    target = np.array([100.0, -50.0, 300.0])
    q = np.zeros(6)
    alone = dataclasses.replace(robot, self_collision=False)
    u, _, _ = Kernel.pack(robot, Scene(), field, target).evaluate(q)
    u_alone, _, _ = Kernel.pack(alone, Scene(), field, target).evaluate(q)
    assert field.potential(alone, Scene(), target, q) == pytest.approx(u_alone, rel=1e-12)
    repulsion = field.k_r * (1.0 / 2.5 - 1.0 / 10.0)
    assert u - u_alone == pytest.approx(repulsion, rel=1e-9)
    assert u == pytest.approx(field.potential(robot, Scene(), target, q), rel=1e-12)


def test_a_free_body_whose_samples_show_no_clearance_is_refined_not_infinite():
    """One disk per 20 mm segment: the samples' bound (2 - 1 - 10 mm) shows no clearance,
    but the body is 1 mm from the capsule: both potentials refine the piece and stay finite,
    and agree to the refinement's tolerance."""
    robot = Robot((20.0,), disks_per_segment=1, body_radius=0.0, cable_radius=0.0)
    scene = Scene([], [Capsule((0.0, 2.0, 0.0), (0.0, 2.0, 0.0), 1.0)])
    field = PotentialField(d_0=10.0)
    target = np.array([100.0, -50.0, 300.0])
    q = np.zeros(2)
    u, _, clearance = Kernel.pack(robot, scene, field, target).evaluate(q)
    expected = field.potential(robot, scene, target, q)
    assert math.isfinite(expected) and math.isfinite(u)
    assert 1.0 - REFINE_TOLERANCE <= clearance <= 1.0
    repulsion = field.k_r * (1.0 / 1.0 - 1.0 / 10.0)  # one piece, gap 1 mm, d = 0
    assert expected - field.attractive(np.linalg.norm(tip(robot, q) - target)) == (
        pytest.approx(repulsion, rel=1e-6)
    )
    assert abs(u - expected) <= field.k_r * (1.0 / (1.0 - REFINE_TOLERANCE) - 1.0)
