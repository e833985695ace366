"""Kinematic calibration (thesis §4.2.1): recovery, honest standard errors, identifiability, bad input."""

from __future__ import annotations

import argparse
import json
import warnings

import numpy as np
import pytest

from calibration.kinematic import (
    IdentifiabilityWarning,
    KinematicCalibration,
    add_parser,
    calibrate_kinematics,
    calibration_data_from_recording,
    length_jacobian,
    mocap_pose,
    model_lengths,
    parameter_names,
    perturbed_robot,
    simulate_calibration_data,
)
from cdpr.config import RobotConfig, load_robot
from cdpr.kinematics import cable_lengths
from cdpr.recording import Recording
from cdpr.rotations import rpy_to_matrix

MARKER_NOISE = 5e-4  # m per axis and marker: the thesis's Vicon accuracy (§4.2)


@pytest.fixture(scope="module")
def nominal() -> RobotConfig:
    return load_robot("micarosi")


@pytest.fixture(scope="module")
def true_robot(nominal: RobotConfig) -> RobotConfig:
    # 10 mm anchor and 5 mm platform-point errors: what a tape-measured frame gets wrong
    return perturbed_robot(nominal, anchor_std=0.01, platform_std=0.005, seed=3)


@pytest.fixture(scope="module")
def data(true_robot: RobotConfig, nominal: RobotConfig) -> tuple[np.ndarray, ...]:
    # 50 poses, five markers at 0.5 mm each (~0.3 mm, ~1.5 mrad on the pose), encoders 10 um
    return simulate_calibration_data(true_robot, nominal, 50, seed=0, marker_noise=MARKER_NOISE)


def _errors(res: KinematicCalibration, true: RobotConfig) -> tuple[np.ndarray, np.ndarray]:
    return np.linalg.norm(res.anchors - true.a, axis=1), np.linalg.norm(res.platform_points - true.b, axis=1)


def test_model_matches_project_kinematics_and_jacobian_is_exact(true_robot: RobotConfig) -> None:
    rng = np.random.default_rng(1)
    x = np.column_stack(
        [rng.uniform(-0.3, 0.3, (7, 2)), rng.uniform(0.5, 1.2, 7), rng.uniform(-0.3, 0.3, (7, 3))]
    )
    np.testing.assert_allclose(
        model_lengths(x, true_robot.a, true_robot.b), cable_lengths(x, true_robot), atol=1e-14
    )
    J = length_jacobian(x, true_robot.a, true_robot.b)  # (m, N, 7)
    h = 1e-7
    for k in range(7):
        d = np.zeros((true_robot.m, 7))
        d[:, k] = h
        phi = np.column_stack([true_robot.a, true_robot.b, np.zeros(true_robot.m)])
        lp = model_lengths(x, (phi + d)[:, :3], (phi + d)[:, 3:6], (phi + d)[:, 6])
        lm = model_lengths(x, (phi - d)[:, :3], (phi - d)[:, 3:6], (phi - d)[:, 6])
        np.testing.assert_allclose(J[:, :, k].T, (lp - lm) / (2 * h), atol=1e-7)


def test_mocap_pose_inverts_the_marker_body() -> None:
    pose = np.array([0.1, -0.2, 0.9, 0.2, -0.1, 0.3])
    from calibration.kinematic import _MARKERS

    seen = pose[:3] + _MARKERS @ rpy_to_matrix(pose[3:]).T
    np.testing.assert_allclose(mocap_pose(seen), pose, atol=1e-12)


@pytest.mark.parametrize("method", ["gauss-newton", "bounded"])
def test_recovers_perturbed_micarosi_to_half_a_millimetre(
    method: str, nominal: RobotConfig, true_robot: RobotConfig, data: tuple[np.ndarray, ...]
) -> None:
    poses, lengths, delta, _ = data
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentifiabilityWarning)  # well-excited: no warning
        res = calibrate_kinematics(nominal, poses, lengths, method=method)
    assert res.converged and res.identifiable
    ea, eb = _errors(res, true_robot)
    ea0, eb0 = (
        np.linalg.norm(nominal.a - true_robot.a, axis=1),
        np.linalg.norm(nominal.b - true_robot.b, axis=1),
    )
    # from ~17 mm / ~8 mm to sub-millimetre: RMS over the points <= 0.5 mm, every point < 1 mm
    assert np.sqrt(np.mean(ea0**2)) > 0.01 and np.sqrt(np.mean(eb0**2)) > 0.005
    assert np.sqrt(np.mean(ea**2)) <= 0.5e-3
    assert np.sqrt(np.mean(eb**2)) <= 0.5e-3
    assert ea.max() < 1e-3 and eb.max() < 1e-3
    assert np.abs(res.offsets - delta).max() < 1e-3  # homing offsets of up to 25 mm, recovered
    assert np.abs(delta).max() > 0.01
    # the lengths are now explained to the encoder noise (10 um), before: millimetres
    assert res.residual_rms.max() < 3e-5 < 2e-3 < res.residual_rms_before.max()
    # the corrected robot is a valid RobotConfig with the estimated points
    fixed = res.robot()
    np.testing.assert_allclose(fixed.a, res.anchors)
    np.testing.assert_allclose(fixed.b, res.platform_points)
    assert fixed.pulleys == nominal.pulleys and fixed.platform == nominal.platform


def test_both_methods_agree_and_standard_errors_are_honest(
    nominal: RobotConfig, true_robot: RobotConfig, data: tuple[np.ndarray, ...]
) -> None:
    poses, lengths, delta, _ = data
    gn = calibrate_kinematics(nominal, poses, lengths, method="gauss-newton")
    bd = calibrate_kinematics(nominal, poses, lengths, method="bounded")
    np.testing.assert_allclose(gn.parameters, bd.parameters, atol=2e-5)
    truth = np.column_stack([true_robot.a, true_robot.b, delta]).reshape(-1)
    z = (gn.parameters - truth) / gn.standard_errors
    assert np.all(np.isfinite(z))
    # 56 parameters: all within 3.5 sigma, at most 3 % beyond 3 sigma, and not over-cautious
    assert np.abs(z).max() < 3.5
    assert np.mean(np.abs(z) > 3.0) <= 0.03
    assert 0.5 < np.sqrt(np.mean(z**2)) < 1.6
    # sub-millimetre standard errors, and the offsets stay coupled with the anchors
    assert gn.standard_errors.max() < 0.5e-3
    assert len(parameter_names(8)) == gn.parameters.size == 56


def test_without_pose_refinement_mocap_noise_limits_the_thesis_regression(
    nominal: RobotConfig, true_robot: RobotConfig, data: tuple[np.ndarray, ...]
) -> None:
    poses, lengths, delta, _ = data
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        plain = calibrate_kinematics(nominal, poses, lengths, refine_poses=False)
    ea, _ = _errors(plain, true_robot)
    # poses taken as exact: the anchors come out ~mm, and the standard errors say so
    assert np.sqrt(np.mean(ea**2)) > 0.5e-3
    truth = np.column_stack([true_robot.a, true_robot.b, delta]).reshape(-1)
    z = (plain.parameters - truth) / plain.standard_errors
    assert np.abs(z).max() < 3.5


def _poses_and_lengths(true: RobotConfig, x_true: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    from calibration.kinematic import _MARKERS

    rng = np.random.default_rng(seed)
    lengths = cable_lengths(x_true, true) + rng.normal(0.0, 1e-5, (len(x_true), true.m))
    seen = x_true[:, None, :3] + np.einsum("nij,kj->nki", rpy_to_matrix(x_true[:, 3:]), _MARKERS)
    return mocap_pose(seen + rng.normal(0.0, MARKER_NOISE, seen.shape)), lengths


def test_pure_translation_cannot_tell_anchor_from_platform_point(
    nominal: RobotConfig, true_robot: RobotConfig
) -> None:
    rng = np.random.default_rng(5)
    n = 30
    x = np.column_stack([rng.uniform(-0.4, 0.4, (n, 2)), rng.uniform(0.45, 1.25, n), np.zeros((n, 3))])
    poses, lengths = _poses_and_lengths(true_robot, x, 6)
    with pytest.warns(IdentifiabilityWarning, match=r"a_\d\.[xyz].*b_\d\.[xyz]"):
        res = calibrate_kinematics(nominal, poses, lengths, max_iterations=10)
    assert not res.identifiable
    named = res.unexcited_parameters()
    # without rotation only a_i - b_i is seen: for every cable both a_i and b_i are named
    for i in range(nominal.m):
        assert any(p.startswith(f"a_{i}.") for p in named), i
        assert any(p.startswith(f"b_{i}.") for p in named), i
    assert set(res.to_dict()["identifiability"][0]) >= {"cables", "parameters", "kind", "message"}


def test_poses_at_one_point_excite_almost_nothing(nominal: RobotConfig, true_robot: RobotConfig) -> None:
    x = np.tile([0.05, 0.02, 0.8, 0.05, 0.0, 0.1], (20, 1))
    poses, lengths = _poses_and_lengths(true_robot, x, 7)
    with pytest.warns(IdentifiabilityWarning) as caught:
        res = calibrate_kinematics(nominal, poses, lengths, method="bounded", max_iterations=5)
    assert any("do not excite" in str(w.message) for w in caught)
    unexcited = {iss.cables[0] for iss in res.identifiability if iss.kind == "unidentifiable"}
    assert unexcited == set(range(nominal.m))
    # one pose determines at most one combination per cable: most parameters are named
    assert len(res.unexcited_parameters()) >= 5 * nominal.m
    assert np.isinf(res.standard_errors).sum() >= 5 * nominal.m


def test_translation_along_one_axis_is_reported(nominal: RobotConfig, true_robot: RobotConfig) -> None:
    n = 25
    x = np.zeros((n, 6))
    x[:, 0] = np.linspace(-0.4, 0.4, n)
    x[:, 2] = 0.85
    poses, lengths = _poses_and_lengths(true_robot, x, 8)
    with pytest.warns(IdentifiabilityWarning):
        res = calibrate_kinematics(nominal, poses, lengths, max_iterations=10)
    assert not res.identifiable
    assert {c for iss in res.identifiability for c in iss.cables} == set(range(nominal.m))


@pytest.mark.parametrize(
    ("poses", "lengths", "match"),
    [
        (np.zeros((20, 5)), np.ones((20, 8)), r"poses: expected shape \(N, 6\)"),
        (np.zeros((20, 6)), np.ones((20, 7)), r"lengths: expected shape \(N, 8\)"),
        (np.zeros((20, 6)), np.ones((19, 8)), "poses has 20 rows but lengths has 19"),
        (np.zeros((5, 6)), np.ones((5, 8)), "need at least 8"),
        (np.zeros((20, 6)), -np.ones((20, 8)), "lengths: cable lengths must be > 0"),
    ],
)
def test_bad_shapes_are_named(
    nominal: RobotConfig, poses: np.ndarray, lengths: np.ndarray, match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        calibrate_kinematics(nominal, poses, lengths)


def test_nan_is_located(nominal: RobotConfig, data: tuple[np.ndarray, ...]) -> None:
    poses, lengths, _, _ = data
    bad = poses.copy()
    bad[7, 4] = np.nan
    with pytest.raises(ValueError, match=r"poses: non-finite value nan at row 7, column 4"):
        calibrate_kinematics(nominal, bad, lengths)
    badl = lengths.copy()
    badl[3, 2] = np.inf
    with pytest.raises(ValueError, match=r"lengths: non-finite value inf at row 3, column 2"):
        calibrate_kinematics(nominal, poses, badl)
    with pytest.raises(ValueError, match="method: must be one of"):
        calibrate_kinematics(nominal, poses, lengths, method="newton")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"bounds: need finite lower < upper, violated for a_0\.x"):
        lo = np.zeros((8, 7))
        calibrate_kinematics(nominal, poses, lengths, method="bounded", bounds=(lo, lo))


def test_recording_input_and_cli_demo(
    nominal: RobotConfig, data: tuple[np.ndarray, ...], capsys: pytest.CaptureFixture[str]
) -> None:
    poses, lengths, _, _ = data
    n = len(poses)
    cols: dict[str, np.ndarray] = {"t": np.arange(n) * 0.01}
    for i in range(8):
        for k in ("mode", "setpoint", "feedforward", "velocity", "torque"):
            cols[f"{k}_{i}"] = np.zeros(n)
        cols[f"length_{i}"] = lengths[:, i]
    for k in range(6):
        cols[f"mocap_{k}"] = poses[:, k]
    cols["mocap_0"][4] = np.nan  # a marker dropout: that row is left out
    p, l = calibration_data_from_recording(Recording(cols, {"m": 8}))
    assert p.shape == (n - 1, 6) and l.shape == (n - 1, 8)
    with pytest.raises(ValueError, match="no motion-capture pose"):
        calibration_data_from_recording(
            Recording({k: v for k, v in cols.items() if "mocap" not in k}, {"m": 8})
        )

    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["calibrate", "kinematic", "--demo", "--json", "--seed", "2"])
    assert args.func(args, None) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["identifiable"] and out["converged"]
    assert np.sqrt(np.mean(np.square(out["demo"]["anchor_error_m"]))) < 1e-3
    assert max(out["demo"]["anchor_error_before_m"]) > 5e-3
    args = parser.parse_args(["calibrate", "kinematic", "missing.cdpr", "--robot", "micarosi"])
    assert args.func(args, None) == 2  # a clear error, exit code 2
    assert "no such recording" in capsys.readouterr().err
