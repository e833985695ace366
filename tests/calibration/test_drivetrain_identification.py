"""Drivetrain identification (thesis §4.2.3): (4.30) on simulated MiCaRoSi runs, and where it fails."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calibration.drivetrain import (
    EFFECT_NAMES,
    DrivetrainIdentification,
    add_drivetrain_parser,
    fit_winch,
    identify_drivetrain,
    simulate_drivetrain_recording,
)
from cdpr.config import RobotConfig, load_robot
from cdpr.recording import Recording, RecordingWriter, columns_for, read_recording

DURATION = 12.0  # s of 1 kHz data per run: ~20 velocity reversals per cable
VISCOUS = 0.002  # N m s/rad


@pytest.fixture(scope="module")
def robot() -> RobotConfig:
    return load_robot("micarosi")


def _run(
    robot: RobotConfig, friction: dict[str, Any], seed: int = 2
) -> tuple[Recording, DrivetrainIdentification]:
    rec = simulate_drivetrain_recording(robot, friction, duration=DURATION, seed=seed)
    return rec, identify_drivetrain(rec, robot)


@pytest.fixture(scope="module")
def viscous(robot: RobotConfig) -> tuple[Recording, DrivetrainIdentification]:
    return _run(robot, {"viscous": VISCOUS})


@pytest.fixture(scope="module")
def stiction(robot: RobotConfig) -> DrivetrainIdentification:
    # Coulomb 0.08 N m with break-away 0.12 N m (Karnopp window 0.05 rad/s)
    return _run(robot, {"viscous": VISCOUS, "coulomb": 0.08, "static": 0.12, "stiction_velocity": 0.05})[1]


def test_viscous_only_recovers_inertia_and_viscous_friction(
    viscous: tuple[Recording, DrivetrainIdentification],
) -> None:
    _, res = viscous
    assert len(res.axes) == 8
    for a in res.axes:
        # rotor + drum inertia of the robot file, 1.51e-4 kg m^2, and the plant's viscous friction
        assert a.params["inertia"] == pytest.approx(a.nominal_inertia, rel=0.03)
        assert a.params["viscous"] == pytest.approx(VISCOUS, rel=0.03)
        assert abs(a.params["coulomb"]) < 1e-3  # nothing like a Coulomb level (2 % of 0.05 N m)
        assert abs(a.params["stiffness"]) < 1e-3
        # honest errors: truth within 4 Newey-West standard errors
        assert abs(a.params["inertia"] - a.nominal_inertia) < 4 * a.se["inertia"]
        assert abs(a.params["viscous"] - VISCOUS) < 4 * a.se["viscous"]
        assert a.feasible
        assert a.residual_rms < 3 * a.noise_floor
        assert a.r2 > 0.999
        fr = a.friction()
        assert fr.viscous == pytest.approx(VISCOUS, rel=0.03)
    assert res.feasible
    assert res.evidence == ()  # no evidence against (4.30)


def test_works_on_a_recording_file(
    viscous: tuple[Recording, DrivetrainIdentification], robot: RobotConfig, tmp_path: Path
) -> None:
    rec, res = viscous
    cols = columns_for(8, ["force"])
    w = RecordingWriter(tmp_path / "run", 8, robot=rec.meta["robot"], channels=["force"], flush_seconds=5.0)
    table = np.column_stack([rec.data[c] for c in cols])
    for row in table[:4000]:
        w.append(row)
    path = w.close()
    back = read_recording(path.parent)
    # the file carries no torque_alignment key: pass it, as for a drive that reports the held torque
    res2 = identify_drivetrain(back, robot, axes=[2], torque_alignment=-0.5)
    assert res2.axes[0].axis == 2
    assert res2.axes[0].params["viscous"] == pytest.approx(VISCOUS, rel=0.05)
    d = res2.to_dict()
    json.dumps(d)
    assert d["axes"][0]["channel"] == "torque_2"


def test_torque_alignment_matters(
    viscous: tuple[Recording, DrivetrainIdentification], robot: RobotConfig
) -> None:
    rec, res = viscous
    # taking the held torque for the one written at the sample is a one-sample (1 ms) shift
    shifted = identify_drivetrain(rec, robot, torque_alignment=0.5)
    ratio = np.mean([a.residual_rms / a.noise_floor for a in res.axes])
    ratio_shifted = np.mean([a.residual_rms / a.noise_floor for a in shifted.axes])
    assert ratio_shifted > 1.3 * ratio
    with pytest.raises(ValueError, match="torque_alignment"):
        identify_drivetrain(rec, robot, torque_alignment=float("nan"))


def test_coulomb_with_stiction_is_reported_at_the_reversals(stiction: DrivetrainIdentification) -> None:
    res = stiction
    for a in res.axes:
        jumps = res.findings("velocity_reversal_jump", a.channel)
        assert len(jumps) == 1
        f = jumps[0]
        assert f.suggests[0] == "coulomb_friction"
        # the residual of the linear part jumps by about twice the Coulomb level
        assert 0.12 < f.details["median_jump_Nm"] < 0.3
        assert f.details["agreeing_fraction"] >= 0.9 and f.details["reversals"] >= 15
        # (4.30) gets the sliding level, but break-away leaves a residual far above the noise
        assert a.params["coulomb"] == pytest.approx(0.08, rel=0.15)
        assert res.findings("unexplained_residual", a.channel)
    for f in res.evidence:
        assert set(f.suggests) <= set(EFFECT_NAMES)
        assert f.channel.startswith("torque_") and np.isfinite(f.statistic)
        assert f.statistic > f.threshold
    d = res.evidence_dicts()[0]
    assert set(d) == {"finding", "kind", "channel", "statistic", "threshold", "suggests", "details"}
    json.dumps(d)


def test_time_varying_friction_is_found(robot: RobotConfig) -> None:
    # Coulomb 0.05 N m, stepping to 0.12 N m at 6 s (a schedule as thesis (3.12))
    _, res = _run(robot, {"viscous": VISCOUS, "coulomb": 0.05, "schedule": [[6.0, 0.12, 0.12]]}, seed=3)
    for a in res.axes:
        tv = res.findings("time_varying_friction", a.channel)
        assert tv, a.channel
        f = next(x for x in tv if x.details["parameter"] == "coulomb")
        vals = f.details["values"]
        assert vals[0] == pytest.approx(0.05, rel=0.2) and vals[-1] == pytest.approx(0.12, rel=0.2)
        assert f.details["trend_per_s"] > 0
        assert "coulomb_friction" in f.suggests


def test_stribeck_friction_makes_4_30_infeasible(robot: RobotConfig) -> None:
    # friction falling from 0.15 to 0.04 N m over ~8 rad/s: (4.30) answers with a negative f_v
    _, res = _run(robot, {"viscous": 0.0005, "coulomb": 0.04, "static": 0.15, "stribeck_velocity": 8.0})
    assert not res.feasible
    for a in res.axes:
        assert not a.feasible
        bad = res.findings("infeasible_parameter", a.channel)
        assert any(f.details["parameter"] == "viscous" and "stribeck_friction" in f.suggests for f in bad)
        assert a.params["viscous"] < 0


def test_fit_winch_recovers_exact_parameters() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(5000) * 1e-3
    th = np.sin(3 * t) + 0.3 * np.sin(7 * t)
    om = 3 * np.cos(3 * t) + 2.1 * np.cos(7 * t)
    al = -9 * np.sin(3 * t) - 14.7 * np.sin(7 * t)
    y = 2e-4 * al + 3e-3 * om + 0.05 * np.sign(om) + 0.01 * th - 0.02 + rng.normal(0, 1e-4, t.size)
    p, se, e = fit_winch(th, om, al, y)
    expected = {"inertia": 2e-4, "viscous": 3e-3, "coulomb": 0.05, "stiffness": 0.01, "offset": -0.02}
    for k, v in expected.items():
        assert abs(p[k] - v) < 5 * se[k] + 1e-12, k
    assert np.std(e) < 1.5e-4


def test_bad_input_is_named(viscous: tuple[Recording, DrivetrainIdentification], robot: RobotConfig) -> None:
    rec, _ = viscous
    no_force = Recording({k: v for k, v in rec.data.items() if not k.startswith("force_")}, rec.meta)
    with pytest.raises(ValueError, match="no cable force"):
        identify_drivetrain(no_force, robot)
    jitter = {k: v[:2000].copy() for k, v in rec.data.items()}
    jitter["t"][500:] += 0.0005
    with pytest.raises(ValueError, match="not uniformly sampled"):
        identify_drivetrain(Recording(jitter, rec.meta), robot)
    nan = {k: v[:2000].copy() for k, v in rec.data.items()}
    nan["torque_4"][77] = np.nan
    with pytest.raises(ValueError, match=r"torque_4: non-finite value at row 77"):
        identify_drivetrain(Recording(nan, rec.meta), robot)
    with pytest.raises(ValueError, match="axes: 9 is not an axis"):
        identify_drivetrain(rec, robot, axes=[9])
    with pytest.raises(ValueError, match="recording has 8 axes but robot"):
        b6 = robot.platform_points[:6]
        six = robot.replace(anchors=robot.anchors[:6], platform_points=b6, pulleys=None)
        identify_drivetrain(rec, six)


def test_cli_reports_json(robot: RobotConfig, capsys: pytest.CaptureFixture[str]) -> None:
    p = argparse.ArgumentParser()
    add_drivetrain_parser(p.add_subparsers(dest="sub"))
    args = p.parse_args(["drivetrain", "missing.cdpr", "--json"])
    assert args.func(args, None) == 2
    assert "no such recording" in capsys.readouterr().err
