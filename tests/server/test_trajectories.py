"""Tests for server/trajectories.py: C^2 references, their validation and the REST request model."""

from __future__ import annotations

import dataclasses
import json
import math
import pickle
import time
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
import pytest
from pydantic import ValidationError

from cdpr.config import RobotConfig, load_robot
from cdpr.dynamics import feedforward_wrench
from cdpr.kinematics import structure_matrix
from cdpr.rotations import euler_rates_to_world_rates
from cdpr.workspace import capacity_margin
from controllers.stack import TrajectoryPoint
from controllers.tension import min_norm
from server.trajectories import (
    Limits,
    Trajectory,
    TrajectoryError,
    TrajectoryRequest,
    _margin_bound,
    feedforward_wrenches,
    validate,
)

CENTRE = [0.0, 0.0, 0.85, 0.0, 0.0, 0.0]


@pytest.fixture(scope="module")
def robot() -> RobotConfig:
    return load_robot("micarosi")


@pytest.fixture(scope="module")
def limits(robot: RobotConfig) -> Limits:
    return Limits.for_robot(robot)


def _waypoints(n: int = 6, duration: float = 10.0, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Unevenly timed waypoints well inside the MiCaRoSi workspace, small rotations."""
    rng = np.random.default_rng(seed)
    dt = rng.uniform(0.5, 1.5, n - 1)
    times = np.concatenate([[0.0], np.cumsum(dt)]) * duration / dt.sum()
    poses = np.zeros((n, 6))
    poses[:, 0] = rng.uniform(-0.15, 0.15, n)
    poses[:, 1] = rng.uniform(-0.15, 0.15, n)
    poses[:, 2] = rng.uniform(0.75, 0.95, n)
    poses[:, 3:] = rng.uniform(-0.08, 0.08, (n, 3))
    return times, poses


def _circle(step: float = 0.05) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Thesis (4.33): centre (0.15, 0.005, 0.85) m, radius 0.15 m, omega = 0.5 rad/s, one turn."""
    w = 0.5
    t = np.arange(0.0, 4 * np.pi + 1e-9, step)
    P = np.zeros((len(t), 6))
    P[:, 0] = 0.15 + 0.15 * np.cos(w * t - np.pi / 2)
    P[:, 1] = -0.145 + 0.15 + 0.15 * np.sin(w * t - np.pi / 2)
    P[:, 2] = 0.85
    V = np.zeros_like(P)
    V[:, 0] = -0.15 * w * np.sin(w * t - np.pi / 2)
    V[:, 1] = 0.15 * w * np.cos(w * t - np.pi / 2)
    return t, P, V


def _rejection(fn: Callable[..., object], *args: Any, **kwargs: Any) -> TrajectoryError:
    with pytest.raises(TrajectoryError) as info:
        fn(*args, **kwargs)
    return info.value


# --- smoothness ------------------------------------------------------------------------------
@pytest.mark.parametrize("style", ["smooth", "stop"])
def test_waypoint_trajectory_is_c2_at_joints(robot: RobotConfig, style: Literal["smooth", "stop"]) -> None:
    """Pose, velocity and acceleration just left and right of every interior waypoint agree,
    and the acceleration from a second difference of *poses* across the joint matches.

    Tolerances: across 2 eps = 2e-9 s a continuous pose, velocity or acceleration changes
    by less than 2 eps times its (bounded) derivative, < 1e-9; the tolerances add polynomial
    round-off.  A broken join (a wrong Hermite coefficient) jumps by 1e-3 or more.
    """
    times, poses = _waypoints()
    tr = Trajectory.from_waypoints(times, poses, robot, style=style)
    eps = 1e-9
    for tk in times[1:-1]:
        left, right = tr.sample(tk - eps), tr.sample(tk + eps)
        np.testing.assert_allclose(left.pose, right.pose, rtol=0, atol=1e-9)
        np.testing.assert_allclose(left.velocity, right.velocity, rtol=0, atol=1e-8)
        np.testing.assert_allclose(left.acceleration, right.acceleration, rtol=0, atol=1e-7)
        h = 1e-3  # second difference straddling the joint
        fd = (tr.sample(tk + h).pose - 2 * tr.sample(tk).pose + tr.sample(tk - h).pose) / h**2
        np.testing.assert_allclose(fd, tr.sample(tk).acceleration, atol=2e-3)
    if style == "stop":  # at rest at every waypoint, on the straight line between them
        for k, tk in enumerate(times):
            np.testing.assert_allclose(tr.sample(tk).velocity, 0, atol=1e-12)
            np.testing.assert_allclose(tr.sample(tk).pose, poses[k], atol=1e-12)
        mid = 0.5 * (times[1] + times[2])
        np.testing.assert_allclose(tr.sample(mid).pose, 0.5 * (poses[1] + poses[2]), atol=1e-12)
    else:  # passes through the interior waypoints without stopping
        for k, tk in enumerate(times):
            np.testing.assert_allclose(tr.sample(tk).pose, poses[k], atol=1e-12)
        assert min(np.linalg.norm(tr.sample(tk).velocity) for tk in times[1:-1]) > 1e-3


def test_velocity_and_acceleration_are_the_derivatives_of_the_pose(robot: RobotConfig) -> None:
    """Central differences of sample(t).pose: velocity to 1e-6 (h = 1e-4 s: truncation
    h^2/6 |jerk| ~ 1e-9), acceleration to 1e-5 (h = 1e-3 s: h^2/12 |snap| ~ 1e-7)."""
    times, poses = _waypoints()
    tr = Trajectory.from_waypoints(times, poses, robot)
    for t in np.random.default_rng(0).uniform(0.01, times[-1] - 0.01, 40):
        h = 1e-4
        v_fd = (tr.sample(t + h).pose - tr.sample(t - h).pose) / (2 * h)
        np.testing.assert_allclose(tr.sample(t).velocity, v_fd, atol=1e-6)
        h = 1e-3
        a_fd = (tr.sample(t + h).pose - 2 * tr.sample(t).pose + tr.sample(t - h).pose) / h**2
        np.testing.assert_allclose(tr.sample(t).acceleration, a_fd, atol=1e-5)
        a_fd2 = (tr.sample(t + h).velocity - tr.sample(t - h).velocity) / (2 * h)
        np.testing.assert_allclose(tr.sample(t).acceleration, a_fd2, atol=1e-5)


def test_endpoints_at_rest_and_clamped(robot: RobotConfig) -> None:
    times, poses = _waypoints()
    tr = Trajectory.from_waypoints(times, poses, robot)
    for t, pose in ((0.0, poses[0]), (tr.duration, poses[-1])):
        p = tr.sample(t)
        np.testing.assert_allclose(p.pose, pose, atol=1e-12)
        np.testing.assert_allclose(p.velocity, 0, atol=1e-12)
        np.testing.assert_allclose(p.acceleration, 0, atol=1e-12)
    for t, pose in ((-3.0, poses[0]), (tr.duration + 5.0, poses[-1])):
        p = tr.sample(t)
        assert isinstance(p, TrajectoryPoint)
        np.testing.assert_array_equal(p.pose, pose)
        np.testing.assert_array_equal(p.velocity, np.zeros(6))
        np.testing.assert_array_equal(p.acceleration, np.zeros(6))
    np.testing.assert_array_equal(tr.start_pose, poses[0])
    np.testing.assert_array_equal(tr.end_pose, poses[-1])
    # a returned point is the caller's: changing it does not change the trajectory
    tr.sample(tr.duration + 1).pose[:] = 99.0
    np.testing.assert_array_equal(tr.end_pose, poses[-1])
    with pytest.raises(ValueError):
        tr.sample(float("nan"))


def test_sample_many_matches_sample(robot: RobotConfig) -> None:
    times, poses = _waypoints()
    tr = Trajectory.from_waypoints(times, poses, robot)
    ts = np.concatenate([[-1.0, 0.0], np.linspace(0, tr.duration, 57), times, [tr.duration + 1]])
    P, V, A = tr.sample_many(ts)
    for k, t in enumerate(ts):
        p = tr.sample(t)
        np.testing.assert_allclose(P[k], p.pose, atol=1e-13)
        np.testing.assert_allclose(V[k], p.velocity, atol=1e-12)
        np.testing.assert_allclose(A[k], p.acceleration, atol=1e-11)


def test_samples_of_a_quintic_are_reproduced_exactly() -> None:
    """The not-a-knot quintic spline through samples of a quintic polynomial is that
    polynomial: between the samples the interpolant matches it to round-off."""
    c = np.random.default_rng(5).normal(0, 0.01, (6, 6))  # coefficient k of coordinate d: c[k, d]
    t = np.linspace(0, 3, 13) ** 1.2

    def poly(s: np.ndarray, der: int = 0) -> np.ndarray:
        p = np.polynomial.polynomial
        return np.stack([p.polyval(s, p.polyder(c[:, d], der)) for d in range(6)], axis=-1)

    tr = Trajectory.from_samples(t, poly(t), None, validate=False)
    mid = 0.5 * (t[1:] + t[:-1])
    P, V, A = tr.sample_many(mid)
    np.testing.assert_allclose(P, poly(mid), atol=1e-10)
    np.testing.assert_allclose(V, poly(mid, 1), atol=1e-9)
    np.testing.assert_allclose(A, poly(mid, 2), atol=1e-8)
    # given derivatives are honoured at the samples (quintic Hermite)
    tr2 = Trajectory.from_samples(t, poly(t), None, poly(t, 1), poly(t, 2), validate=False)
    _, V2, A2 = tr2.sample_many(t)
    np.testing.assert_allclose(V2, poly(t, 1), atol=1e-12)
    np.testing.assert_allclose(A2, poly(t, 2), atol=1e-12)


# --- what validates ------------------------------------------------------------------------
def test_thesis_circle_from_samples_validates(robot: RobotConfig) -> None:
    """The circle of thesis (4.33) sampled every 50 ms validates with the default limits;
    the interpolated velocity is the circle's (0.075 m/s tangential) and a tension
    distribution inside [f_min, f_max] exists along it (checked independently)."""
    t, P, V = _circle()
    tr = Trajectory.from_samples(t, P, robot)
    assert tr.validation is not None and tr.validation.min_capacity_margin > 0
    ts = np.linspace(1.0, t[-1] - 1.0, 200)
    _, Vi, _ = tr.sample_many(ts)
    w = 0.5
    np.testing.assert_allclose(Vi[:, 0], -0.075 * np.sin(w * ts - np.pi / 2), atol=2e-5)
    np.testing.assert_allclose(Vi[:, 1], 0.075 * np.cos(w * ts - np.pi / 2), atol=2e-5)
    # independent tension check at every 25th validation sample
    grid = np.arange(0.0, tr.duration, 0.25)
    X, Xd, Xdd = tr.sample_many(grid)
    W = feedforward_wrenches(X, Xd, Xdd, robot)
    A = structure_matrix(X, robot)
    for a, wr in zip(A, W, strict=True):
        res = min_norm(a, wr, robot.tension.min, robot.tension.max)
        assert res.feasible and res.residual < 1e-8
    # with the sampled velocities given it validates too
    Trajectory.from_samples(t, P, robot, velocities=V)


def test_sixty_second_twenty_waypoint_trajectory_validates(robot: RobotConfig) -> None:
    """Validation cost of a 60 s, 20-waypoint MiCaRoSi trajectory (printed, not asserted)."""
    rng = np.random.default_rng(1)
    n = 20
    poses = np.zeros((n, 6))
    poses[:, 0] = rng.uniform(-0.2, 0.2, n)
    poses[:, 1] = rng.uniform(-0.2, 0.2, n)
    poses[:, 2] = rng.uniform(0.7, 1.0, n)
    poses[:, 3:] = rng.uniform(-0.1, 0.1, (n, 3))
    t0 = time.perf_counter()
    tr = Trajectory.from_waypoints(np.linspace(0, 60, n), poses, robot)
    elapsed = time.perf_counter() - t0
    rep = tr.validation
    assert rep is not None and rep.samples >= 6000
    t0 = time.perf_counter()
    exact = validate(tr, robot, exact=True)
    elapsed_exact = time.perf_counter() - t0
    assert exact.exact_samples == exact.samples
    assert exact.min_capacity_margin >= rep.min_capacity_margin  # the report's value is a lower bound
    t0 = time.perf_counter()
    for k in range(10_000):
        tr.sample(k * 0.006)
    per_sample = (time.perf_counter() - t0) / 10_000
    print(
        f"\n60 s / 20 waypoints: {rep.samples} samples, build+validate {elapsed:.3f} s "
        f"({rep.exact_samples} exact margins), exact everywhere {elapsed_exact:.3f} s; "
        f"sample(t) {per_sample * 1e6:.1f} us"
    )


def test_margin_bound_never_exceeds_the_exact_margin(robot: RobotConfig) -> None:
    """The cheap certificate that settles most samples is a true lower bound."""
    rng = np.random.default_rng(2)
    N = 400
    X = np.zeros((N, 6))
    X[:, :3] = rng.uniform([-0.45, -0.45, 0.4], [0.45, 0.45, 1.3], (N, 3))
    X[:, 3:] = rng.uniform(-0.3, 0.3, (N, 3))
    A = structure_matrix(X, robot)
    W = np.zeros((N, 6))
    W[:, 2] = 2.6 * 9.81
    W += rng.normal(0, 5, (N, 6))
    bound = _margin_bound(A, W, robot.tension.min, robot.tension.max)
    exact = capacity_margin(A, W[:, None, :], robot.tension.min, robot.tension.max)
    assert np.all(bound <= exact + 1e-9)
    assert np.mean(bound > 0) > 0.2  # and it is useful


def test_feedforward_wrenches_match_the_single_sample_model(robot: RobotConfig) -> None:
    """The vectorised inverse nominal model equals cdpr.dynamics.feedforward_wrench (3.35),
    here with a centre-of-mass offset so that every term contributes."""
    plat = robot.platform.model_dump()
    plat["com"] = [0.01, -0.02, 0.03]
    r2 = robot.replace(nominal_platform=plat)
    rng = np.random.default_rng(4)
    N = 25
    X = np.column_stack([rng.uniform(-0.2, 0.2, (N, 3)), rng.uniform(-0.4, 0.4, (N, 3))])
    Xd = rng.normal(0, 0.5, (N, 6))
    Xdd = rng.normal(0, 2.0, (N, 6))
    W = feedforward_wrenches(X, Xd, Xdd, r2)
    for k in range(N):
        omega = euler_rates_to_world_rates(X[k, 3:]) @ Xd[k, 3:]
        xbar = np.concatenate([X[k], Xd[k, :3], omega])
        ref = feedforward_wrench(xbar, Xdd[k], r2.controller_platform, r2.gravity)
        np.testing.assert_allclose(W[k], ref, rtol=1e-10, atol=1e-10)


def test_hold(robot: RobotConfig) -> None:
    tr = Trajectory.hold(CENTRE, robot)
    assert tr.duration == 0.0 and tr.kind == "hold"
    for t in (-1.0, 0.0, 3.0):
        p = tr.sample(t)
        np.testing.assert_array_equal(p.pose, CENTRE)
        np.testing.assert_array_equal(p.velocity, np.zeros(6))
    tr2 = Trajectory.hold(CENTRE, robot, duration=2.0)
    P, V, _ = tr2.sample_many([0.0, 1.0, 2.0])
    np.testing.assert_allclose(P, np.tile(CENTRE, (3, 1)), atol=1e-15)
    np.testing.assert_allclose(V, 0, atol=1e-15)
    err = _rejection(Trajectory.hold, [0.0, 0.0, 1.5, 0, 0, 0], robot)
    assert err.limit == "workspace"


# --- what is rejected ------------------------------------------------------------------------
def test_waypoint_outside_the_workspace_box_is_named(robot: RobotConfig) -> None:
    poses = [CENTRE, [0.2, 0, 0.85, 0, 0, 0], [0.2, 0.1, 1.45, 0, 0, 0], CENTRE]
    err = _rejection(Trajectory.from_waypoints, [0, 2, 4, 6], poses, robot)
    assert err.limit == "workspace"
    assert err.index == 2 and err.item == "waypoint" and err.time == 4.0
    assert "waypoint 2" in str(err) and "workspace box" in str(err) and "z = 1.45" in str(err)
    assert err.pose == poses[2]


def test_waypoint_outside_the_wrench_feasible_workspace_is_named(robot: RobotConfig) -> None:
    """Inside the box but rolled 1.2 rad: even at rest the cables cannot hold it."""
    poses = [CENTRE, [0.1, 0, 0.85, 0, 0, 0], [0.1, 0, 0.85, 1.2, 0, 0]]
    err = _rejection(Trajectory.from_waypoints, [0, 3, 8], poses, robot, style="stop")
    assert err.limit == "workspace" and err.index == 2 and err.item == "waypoint"
    assert "wrench-feasible workspace" in str(err) and "capacity margin" in str(err)
    assert err.value is not None and err.value < 0


def test_path_leaving_the_workspace_between_waypoints(robot: RobotConfig) -> None:
    """Waypoints inside, the path outside: named as the first check sample past the box."""
    poses = [[0.45, 0, 0.85, 0, 0, 0], [0.49, 0.0, 0.85, 0, 0, 0], [0.45, 0.1, 0.85, 0, 0, 0]]
    err = _rejection(Trajectory.from_waypoints, [0, 0.3, 3.0], poses, robot)
    assert err.limit == "workspace" and err.item == "check sample"
    assert err.pose is not None and err.pose[0] > 0.5
    assert err.time is not None and 0.3 < err.time < 3.0
    assert "between waypoints 1 and 2" in str(err)
    # the sample before it was inside: it is the first offending one
    tr = Trajectory.from_waypoints([0, 0.3, 3.0], poses, robot, validate=False)
    assert tr.sample(err.time - 0.01).pose[0] <= 0.5


def test_too_fast_is_rejected_with_velocity(robot: RobotConfig, limits: Limits) -> None:
    """0.8 m in 0.8 s rest to rest: peak 1.875 m/s > 1.54 m/s; peak acceleration 7.2 m/s^2
    is inside 1 g and the tensions suffice, so the velocity limit is what breaks."""
    poses = [[-0.4, 0, 0.85, 0, 0, 0], [0.4, 0, 0.85, 0, 0, 0]]
    err = _rejection(Trajectory.from_waypoints, [0, 0.8], poses, robot)
    assert err.limit == "velocity" and err.item == "check sample"
    assert err.value is not None and err.value > limits.max_linear_speed
    assert err.bound == pytest.approx(limits.max_linear_speed)
    assert "linear speed" in str(err)
    # the first offending sample: the one before is within the limit
    tr = Trajectory.from_waypoints([0, 0.8], poses, robot, validate=False)
    assert err.time is not None
    assert np.linalg.norm(tr.sample(err.time - 0.01).velocity[:3]) <= limits.max_linear_speed
    # slower, it passes
    Trajectory.from_waypoints([0, 1.6], poses, robot)
    # turning too fast about z (0.2 rad in 1 s peaks at 0.375 rad/s)
    slow = dataclasses.replace(limits, max_angular_rate=0.3)
    err = _rejection(Trajectory.from_waypoints, [0, 1], [CENTRE, [0, 0, 0.85, 0, 0, 0.2]], robot, slow)
    assert err.limit == "velocity" and "angular rate" in str(err) and err.bound == 0.3


def test_too_much_acceleration_is_rejected(robot: RobotConfig, limits: Limits) -> None:
    lim = dataclasses.replace(limits, max_linear_acceleration=2.0)
    err = _rejection(Trajectory.from_waypoints, [0, 0.5], [CENTRE, [0.1, 0, 0.85, 0, 0, 0]], robot, lim)
    assert err.limit == "acceleration" and err.bound == 2.0 and "linear acceleration" in str(err)


def test_acceleration_beyond_the_tensions_is_tension(robot: RobotConfig, limits: Limits) -> None:
    """5 cm up in 30 ms, rest to rest: up to 320 m/s^2, i.e. 830 N on a 2.6 kg platform,
    far more than the upper cables' 150 N can give.  The speed and acceleration limits are
    lifted so that the cable tensions are what is tested.

    The limit is ``"tension"``, not ``"workspace"``: the pose itself is inside the
    wrench-feasible workspace (at rest the margin is > 20 N); it is the inertia of the
    motion that needs tensions beyond [f_min, f_max].  ``"workspace"`` is reserved for
    poses the cables cannot hold even at rest (see the rolled waypoint above).
    """
    lim = dataclasses.replace(
        limits, max_linear_speed=100.0, max_cable_speed=100.0, max_linear_acceleration=1e4
    )
    err = _rejection(Trajectory.from_waypoints, [0, 0.03], [CENTRE, [0, 0, 0.9, 0, 0, 0]], robot, lim)
    assert err.limit == "tension" and err.item == "check sample"
    assert err.value is not None and err.value < 0  # the capacity margin
    assert "not tension-feasible" in str(err)
    # independently: at that sample no distribution inside the limits exists
    tr = Trajectory.from_waypoints([0, 0.03], [CENTRE, [0, 0, 0.9, 0, 0, 0]], robot, validate=False)
    assert err.time is not None
    p = tr.sample(err.time)
    omega = euler_rates_to_world_rates(p.pose[3:]) @ p.velocity[3:]
    w = feedforward_wrench(np.concatenate([p.pose, p.velocity[:3], omega]), p.acceleration,
                           robot.controller_platform, robot.gravity)  # fmt: skip
    assert not min_norm(structure_matrix(p.pose, robot), w, robot.tension.min, robot.tension.max).feasible
    # the same move in 1 s is fine
    Trajectory.from_waypoints([0, 1.0], [CENTRE, [0, 0, 0.9, 0, 0, 0]], robot, lim)


def test_nan_is_rejected_with_finite(robot: RobotConfig) -> None:
    poses = [CENTRE, [0.1, math.nan, 0.85, 0, 0, 0], CENTRE]
    err = _rejection(Trajectory.from_waypoints, [0, 1, 2], poses, robot)
    assert err.limit == "finite" and err.index == 1 and "waypoint 1" in str(err)
    err = _rejection(Trajectory.from_samples, [0, 1, math.inf], [CENTRE] * 3, robot)
    assert err.limit == "finite" and err.index == 2
    vel = np.zeros((3, 6))
    vel[1, 4] = math.nan
    err = _rejection(Trajectory.from_samples, [0, 1, 2], [CENTRE] * 3, robot, velocities=vel)
    assert err.limit == "finite" and err.index == 1 and "velocity" in str(err)


def test_non_monotonic_time_is_rejected_naming_the_index(robot: RobotConfig) -> None:
    poses = [CENTRE, [0.05, 0, 0.85, 0, 0, 0], [0.1, 0, 0.85, 0, 0, 0], CENTRE]
    err = _rejection(Trajectory.from_waypoints, [0, 1, 3, 2.5], poses, robot)
    assert err.limit == "time" and err.index == 3 and err.time == 2.5
    assert "waypoint 3" in str(err) and "t = 3.000 s" in str(err)
    err = _rejection(Trajectory.from_samples, [0, 1, 1, 2], poses, robot)
    assert err.limit == "time" and err.index == 2 and "sample 2" in str(err)
    err = _rejection(Trajectory.from_waypoints, [-1, 1], poses[:2], robot)
    assert err.limit == "time" and err.index == 0


def test_shape_errors(robot: RobotConfig) -> None:
    assert _rejection(Trajectory.from_waypoints, [0, 1], [CENTRE], robot).limit == "shape"
    assert _rejection(Trajectory.from_waypoints, [0], [CENTRE], robot).limit == "shape"
    assert _rejection(Trajectory.from_waypoints, [0, 1], [[0, 0, 0.85]] * 2, robot).limit == "shape"
    err = _rejection(Trajectory.from_samples, [0, 1], [CENTRE] * 2, robot, velocities=np.zeros((3, 6)))
    assert err.limit == "shape"


def test_start_far_from_the_present_pose_is_rejected(robot: RobotConfig) -> None:
    times, poses = _waypoints()
    err = _rejection(
        Trajectory.from_waypoints, times, poses, robot, start_pose=poses[0] + [0.05, 0, 0, 0, 0, 0]
    )
    assert err.limit == "start" and err.index == 0 and "present pose" in str(err)
    turned = poses[0] + [0, 0, 0, 0, 0, 0.1]
    err = _rejection(Trajectory.from_waypoints, times, poses, robot, start_pose=turned)
    assert err.limit == "start"
    # within the tolerance (and with an angle that differs by a full turn) it passes
    near = poses[0] + [0.003, 0, 0, 0, 0, 2 * np.pi]
    Trajectory.from_waypoints(times, poses, robot, start_pose=near)


def test_sampled_trajectory_starting_too_fast_is_rejected(robot: RobotConfig) -> None:
    """The reference steps from rest to the first sample's velocity: bounded by max_step_speed."""
    t = np.linspace(0, 1, 11)
    P = np.tile(CENTRE, (11, 1))
    P[:, 0] = 0.5 * t - 0.25  # 0.5 m/s from the first sample on
    err = _rejection(Trajectory.from_samples, t, P, robot)
    assert err.limit == "velocity" and err.index == 0 and err.item == "sample"
    assert "start" in str(err) and err.bound == 0.1


def test_error_is_picklable_and_json_ready(robot: RobotConfig) -> None:
    err = _rejection(Trajectory.from_waypoints, [0, 1, 1], [CENTRE] * 3, robot)
    back = pickle.loads(pickle.dumps(err))
    assert isinstance(back, TrajectoryError) and str(back) == str(err)
    assert back.to_dict() == err.to_dict()
    json.dumps(err.to_dict())


# --- storage and transport ------------------------------------------------------------------
def test_pickle_round_trip_samples_identically(robot: RobotConfig) -> None:
    times, poses = _waypoints()
    ts = np.linspace(-1, times[-1] + 1, 301)
    for tr in (
        Trajectory.from_waypoints(times, poses, robot),
        Trajectory.from_samples(*_circle()[:2], robot),
        Trajectory.hold(CENTRE, robot),
    ):
        back = pickle.loads(pickle.dumps(tr))
        assert back.duration == tr.duration
        for a, b in zip(back.sample_many(ts), tr.sample_many(ts), strict=True):
            np.testing.assert_array_equal(a, b)
        for t in ts[::10]:
            np.testing.assert_array_equal(back.sample(t).acceleration, tr.sample(t).acceleration)


def test_to_dict_from_dict_round_trip(robot: RobotConfig) -> None:
    times, poses = _waypoints()
    t, P, V = _circle()
    ts = np.linspace(-1, 15, 401)
    for tr in (
        Trajectory.from_waypoints(times, poses, robot, style="stop", name="stops"),
        Trajectory.from_samples(t, P, robot, velocities=V, name="circle"),
        Trajectory.hold(CENTRE, robot, duration=1.5),
    ):
        d = json.loads(json.dumps(tr.to_dict()))
        assert d["kind"] == tr.kind and d["times"] == tr.knot_times.tolist()
        back = Trajectory.from_dict(d, robot)
        assert back.validation is not None and back.name == tr.name and back.kind == tr.kind
        for a, b in zip(back.sample_many(ts), tr.sample_many(ts), strict=True):
            np.testing.assert_array_equal(a, b)
        assert Trajectory.from_dict(d).validation is None  # without a robot: not validated
    with pytest.raises(TrajectoryError):
        Trajectory.from_dict({"kind": "spiral", "times": [0], "poses": [CENTRE]})


# --- the REST request ------------------------------------------------------------------------
def test_request_builds_a_trajectory(robot: RobotConfig) -> None:
    body = {
        "kind": "waypoints",
        "times": [0, 2.0, 4],
        "poses": [CENTRE, [0.1, 0.05, 0.9, 0, 0, 0.1], CENTRE],
        "name": "triangle",
    }
    tr = TrajectoryRequest.model_validate(body).build(robot)
    assert tr.name == "triangle" and tr.duration == 4.0 and tr.style == "smooth"
    tr2 = TrajectoryRequest.model_validate_json(json.dumps(body)).build(robot)
    np.testing.assert_array_equal(tr2.sample(1.3).pose, tr.sample(1.3).pose)
    t, P, V = _circle(0.2)
    req = TrajectoryRequest(kind="samples", times=t.tolist(), poses=P.tolist(), velocities=V.tolist())
    assert req.build(robot).kind == "samples"


def test_request_rejects_extra_fields_and_strings_for_numbers() -> None:
    good = {"kind": "waypoints", "times": [0.0, 1.0], "poses": [CENTRE, CENTRE]}
    TrajectoryRequest.model_validate(good)
    for bad in (
        {**good, "speed": 2.0},  # unknown key
        {**good, "times": ["0", "1"]},  # strings for numbers (strict)
        {**good, "poses": [CENTRE, ["0", 0, 0.85, 0, 0, 0]]},
        {**good, "poses": [CENTRE, [0, 0, 0.85, 0, 0]]},  # five values
        {**good, "kind": "spline"},
        {**good, "name": "x" * 65},
        {**good, "velocities": [[0.0] * 6] * 2},  # only for samples
    ):
        with pytest.raises(ValidationError):
            TrajectoryRequest.model_validate(bad)
        with pytest.raises(ValidationError):
            TrajectoryRequest.model_validate_json(json.dumps(bad))


def test_request_build_raises_trajectory_error(robot: RobotConfig) -> None:
    req = TrajectoryRequest(kind="waypoints", times=[0.0, 1.0], poses=[CENTRE, [0.9, 0, 0.85, 0, 0, 0]])
    err = _rejection(req.build, robot)
    assert err.limit == "workspace" and err.index == 1
    req = TrajectoryRequest(kind="waypoints", times=[0.0, 1.0], poses=[CENTRE, CENTRE])
    assert _rejection(req.build, robot, start_pose=[0.3, 0, 0.85, 0, 0, 0]).limit == "start"


def test_limits_for_robot(robot: RobotConfig) -> None:
    lim = Limits.for_robot(robot)
    v_drum = 314.159 * 0.019575
    assert lim.max_cable_speed == pytest.approx(0.5 * v_drum)
    rho = float(np.linalg.norm(robot.b, axis=1).max())
    # any motion within both limits keeps every cable within the cable-speed budget
    assert lim.max_linear_speed + rho * lim.max_angular_rate == pytest.approx(lim.max_cable_speed)
    assert lim.max_linear_acceleration == pytest.approx(9.81)
    assert lim.min_capacity_margin == pytest.approx(0.1 * 2.6 * 9.81)
    assert lim.check_interval == 0.01
    with pytest.raises(ValueError):
        Limits(1.0, 1.0, 1.0, 1.0, check_interval=0.0)
    with pytest.raises(ValueError):
        Limits(-1.0, 1.0, 1.0, 1.0)
