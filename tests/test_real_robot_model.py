"""The real-robot model (contiplan.sim.calibration.arc_*): its mechanics against independent
checks, a fit that recovers known parameters from synthetic measurements, and, where the
FTDCR v4 recording is present, the held-out error of a fit to its training file."""

from __future__ import annotations

import importlib.util
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from contiplan.errors import InputError
from contiplan.robot.cables import cable_length_changes
from contiplan.robot.kinematics import Robot, tip
from contiplan.sim.calibration.arc_fit import FitOptions, fit_arc_model
from contiplan.sim.calibration.arc_model import ArcParameters, hole_angles, predict, rest
from contiplan.sim.calibration.arc_statics import cable_law, hysteresis, rest_bends, routing

BENCHMARK = Path(__file__).resolve().parents[1] / "benchmarks" / "real_robot.py"
#: The held-out target on val.csv [mm], the lab's convention (mean offset removed).
TARGET_MM = 6.0


def robot() -> Robot:
    """A robot like the FTDCR v4: three segments of 3 cables at 4.5 mm."""
    return Robot(segment_lengths=(60.0, 62.5, 64.0), disks_per_segment=10, body_radius=5.5,
                 cable_radius=4.5, cable_angles=(0.0, 120.0, 240.0))  # fmt: skip


def truth(r: Robot) -> ArcParameters:
    return ArcParameters(base_position=(3.0, -2.0, -6.0), base_tilt=(1.5, -1.0),
                         hole_turn=(4.0, -6.0, 3.0), bending_stiffness=(6.0, 8.0, 5.0),
                         cable_offset=(0.3, 0.1, 0.4, 0.2, 0.5, 0.0, 0.3, 0.2, 0.1),
                         marker=6.0, friction=(0.01, 0.02, 0.015))  # fmt: skip


def motion(r: Robot, samples: int, rng: np.random.Generator) -> np.ndarray:
    """Slow random cable commands [mm] (S, nN) that bend each segment every way and back."""
    t = np.linspace(0.0, 1.0, samples)[:, None]
    phase = rng.uniform(0, 2 * np.pi, (1, r.n_cables))
    speed = rng.uniform(3.0, 9.0, (1, r.n_cables))
    return 2.5 * np.sin(2 * np.pi * speed * t + phase) + 0.5 * rng.standard_normal((1, 9))


def test_routing_is_contiplans_cable_formula_for_long_chains():
    """A b equals contiplan's cable-length changes (chords between disks) up to their
    L beta^2 / (24 k^2) difference, for bends in every direction."""
    r = replace(robot(), disks_per_segment=200)
    rng = np.random.default_rng(1)
    beta, gamma = rng.uniform(0, 1.2, (50, 3)), rng.uniform(-3, 3, (50, 3))
    q = np.stack([beta, gamma], axis=2).reshape(50, 6)
    bends = np.stack([beta * np.cos(gamma), beta * np.sin(gamma)], axis=2).reshape(50, 6)
    psi = hole_angles(r, ArcParameters.nominal(r))
    assert np.allclose(bends @ routing(r, psi).T, cable_length_changes(r, q), atol=1e-3)


def test_rest_pose_balances_the_moments_and_is_unique():
    """At rest each segment's moment K b (1 + c |b|^2) equals the cables' r tension e summed
    over the cables through it; started from far away Newton finds the same pose."""
    r = robot()
    p = replace(truth(r), stiffening=(0.3, 0.1, 0.2))
    rng = np.random.default_rng(2)
    u = rng.uniform(-3, 5, (40, 9))
    routes = routing(r, hole_angles(r, p))
    k = np.asarray(p.bending_stiffness)
    c = np.asarray(p.stiffening)
    a = rest_bends(routes, k, 1.0, np.asarray(p.cable_offset), u, None, c)
    b = rest_bends(routes, k, 1.0, np.asarray(p.cable_offset), u, rng.normal(0, 1, (40, 6)), c)
    assert a.converged.all() and b.converged.all()
    assert np.allclose(a.bends, b.bends, atol=1e-9)
    tension = cable_law(u + np.asarray(p.cable_offset) - a.bends @ routes.T, 1.0)[0]
    size = np.repeat((a.bends.reshape(-1, 3, 2) ** 2).sum(2), 2, axis=1)
    moment = np.repeat(k, 2) * (1 + np.repeat(c, 2) * size) * a.bends
    assert np.allclose(moment, tension @ routes, atol=1e-8)


def test_slack_cables_do_not_push():
    """Every cable released far: no tension, the robot straight; one pulled: it bends the
    segments it passes towards its hole and no others."""
    r = robot()
    p = replace(truth(r), friction=(0.0,) * 3)
    u = np.full((1, 9), -5.0)
    assert np.allclose(rest(r, p, u).bends, 0.0)
    u[0, 3] = 2.0  # cable 1 of segment 2
    bends = rest(r, p, u).bends.reshape(3, 2)
    psi = hole_angles(r, p)[3]
    assert np.allclose(bends[2], 0.0)
    for i in (0, 1):
        assert np.allclose(np.arctan2(bends[i, 1], bends[i, 0]), psi)


def test_tip_of_the_arcs_is_contiplans_forward_kinematics():
    r = robot()
    p = replace(truth(r), base_position=(0.0, 0.0, 0.0), base_tilt=(0.0, 0.0), marker=0.0,
                friction=(0.0,) * 3)  # fmt: skip
    u = np.random.default_rng(3).uniform(-2, 4, (20, 9))
    bends = rest(r, p, u).bends
    beta = np.hypot(bends[:, 0::2], bends[:, 1::2])
    gamma = np.arctan2(bends[:, 1::2], bends[:, 0::2])
    q = np.column_stack([beta[:, 0], gamma[:, 0], beta[:, 1], gamma[:, 1], beta[:, 2], gamma[:, 2]])
    assert np.allclose(predict(r, p, u), tip(r, q), atol=1e-9)


def test_friction_holds_a_bend_within_its_width_and_follows_beyond():
    path = np.column_stack([np.r_[0.0, 0.05, 0.2, 0.15, 0.05], np.zeros(5)])
    held = hysteresis(path, np.array([0.1]))
    assert np.allclose(held[:, 0], [0.0, 0.0, 0.1, 0.1, 0.1])


def test_bad_commands_are_refused_by_name():
    r = robot()
    with pytest.raises(InputError, match="commands"):
        predict(r, truth(r), np.zeros((5, 8)))
    with pytest.raises(InputError, match=r"commands\[1, 2\]"):
        u = np.zeros((3, 9))
        u[1, 2] = np.nan
        predict(r, truth(r), u)


@pytest.fixture(scope="module")
def synthetic_fit():
    r = robot()
    rng = np.random.default_rng(11)
    u = motion(r, 500, rng)
    measured = predict(r, truth(r), u) + 0.05 * rng.standard_normal((500, 3))
    options = FitOptions(time_limit_s=240.0)
    return r, u, measured, fit_arc_model(r, u, measured, options=options)


def test_fit_recovers_known_parameters(synthetic_fit):
    r, _, _, fit = synthetic_fit
    assert fit.converged, fit.message
    assert fit.rms_mm < 0.15  # the noise's 3-D RMS is 0.087 mm
    got, want = fit.parameters, truth(r)
    assert np.allclose(got.base_position, want.base_position, atol=0.3)
    assert np.allclose(got.base_tilt, want.base_tilt, atol=0.2)
    assert np.allclose(got.hole_turn, want.hole_turn, atol=0.5)
    assert np.allclose(got.bending_stiffness, want.bending_stiffness, rtol=0.03)
    assert np.allclose(got.cable_offset, want.cable_offset, atol=0.03)
    assert abs(got.marker - want.marker) < 0.5
    assert np.allclose(got.friction, want.friction, atol=0.002)


def test_fit_recovers_per_cable_holes_and_stiffening():
    """The chosen model's extra parameters: every hole's own angle and each segment's
    stiffening at large bends, from bends up to about 1 rad."""
    r = robot()
    holes = (4.0, -3.0, 2.0, -6.0, 1.0, 3.0, 2.0, 5.0, -2.0)
    want = replace(truth(r), hole_turn=(0.0,) * 3, hole_offset=holes, stiffening=(0.4, 0.8, 0.3))
    rng = np.random.default_rng(12)
    u = 1.6 * motion(r, 500, rng)
    measured = predict(r, want, u) + 0.05 * rng.standard_normal((500, 3))
    options = FitOptions(hole_offsets=True, stiffening=True, time_limit_s=240.0)
    fit = fit_arc_model(r, u, measured, options=options)
    assert fit.converged, fit.message
    assert fit.rms_mm < 0.15
    got = fit.parameters
    assert np.allclose(got.hole_offset, holes, atol=0.5)
    assert np.allclose(got.stiffening, want.stiffening, atol=0.05)
    assert np.allclose(got.bending_stiffness, want.bending_stiffness, rtol=0.05)


def test_standard_errors_cover_the_errors(synthetic_fit):
    r, _, _, fit = synthetic_fit
    got, want = fit.parameters, truth(r)
    for i, (a, b) in enumerate(zip(got.bending_stiffness, want.bending_stiffness, strict=True)):
        assert abs(a - b) < 5 * fit.std[f"bending_stiffness[{i}]"] + 1e-6
    assert all(np.isfinite(v) and v >= 0 for v in fit.std.values())


def test_a_fit_out_of_time_says_so_and_returns_finite_parameters(synthetic_fit):
    r, u, measured, _ = synthetic_fit
    # a limit no fit can keep, whatever the machine's speed (half a second was met by a fit on
    # a quiet machine)
    fit = fit_arc_model(r, u[:100], measured[:100], options=FitOptions(time_limit_s=1e-6))
    assert not fit.converged and "time limit" in fit.message
    assert np.all(np.isfinite(predict(r, fit.parameters, u[:100])))


def _benchmark():
    spec = importlib.util.spec_from_file_location("real_robot", BENCHMARK)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def ftdcr():
    bench = _benchmark()
    if not (bench.DATA / "train.csv").exists():
        pytest.skip(f"the FTDCR v4 recording is not in {bench.DATA}")
    r, fit = bench.fit_train()
    return bench, r, fit


def test_ftdcr_calibrated_on_train_predicts_val_within_target(ftdcr):
    bench, r, fit = ftdcr
    assert fit.converged, fit.message
    _, u, measured = bench.load(bench.DATA / "val.csv")
    predicted = predict(r, fit.parameters, u)
    assert np.all(np.isfinite(predicted))
    assert bench.errors(predicted, measured)["rmse_aligned_mm"] <= TARGET_MM
