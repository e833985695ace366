"""RecordingDrive: every cycle of a drive in the run recording format, from the command line."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr.config import load_robot
from cdpr.kinematics import cable_lengths
from cdpr.recording import read_recording
from drivers.base import AxisMode, Command
from drivers.factory import DriveSpec, make_drive, simulated_plant
from drivers.recording import RecordingDrive
from server.cli import main

ROBOT = load_robot("micarosi")


def test_a_recorded_drive_writes_what_it_read_and_wrote(tmp_path) -> None:
    drv = make_drive(ROBOT, DriveSpec(kind="sim", record=str(tmp_path / "run")))
    assert isinstance(drv, RecordingDrive)
    plant = simulated_plant(drv)  # the wrapped drive's plant shows through
    drv.start()
    drv.activate()
    hold = plant.hold_torques.copy()
    reads, truths = [], []
    for k in range(200):
        meas = drv.read()
        reads.append(meas)
        truths.append(plant.state.pose.copy())
        drv.write(Command.uniform(AxisMode.TORQUE, hold + (0.05 if k >= 100 else 0.0)))
    drv.stop()
    rec = read_recording(tmp_path / "run.cdpr")
    assert len(rec) == 200 and rec.meta["control_mode"] == "torque" and rec.meta["channels"] == ["mocap"]
    np.testing.assert_array_equal(rec.t, [m.t for m in reads])
    np.testing.assert_array_equal(rec.axis("length"), np.array([m.lengths for m in reads]))
    np.testing.assert_array_equal(rec.axis("torque"), np.array([m.torques for m in reads]))
    assert np.all(rec.axis("mode") == 3)  # the format's code for torque mode, not CiA 402's 10
    np.testing.assert_allclose(rec.axis("setpoint")[150], hold + 0.05)
    mocap = np.stack([rec.data[f"mocap_{j}"] for j in range(6)], axis=1)
    np.testing.assert_array_equal(mocap, np.array(truths))
    # rigid cables: the encoders and the true pose agree through the kinematics
    np.testing.assert_allclose(cable_lengths(mocap, ROBOT), rec.axis("length"), atol=1e-9)


def test_scenario_run_records_and_refuses_what_it_cannot(tmp_path, capsys) -> None:
    out = tmp_path / "hold"
    assert main(["scenario", "run", "hold", "--record", str(out), "--json"]) == 0
    rec = read_recording(tmp_path / "hold.cdpr")
    dt = ROBOT.sample_times.control
    assert len(rec) == pytest.approx(3.0 / dt, abs=2)
    assert np.all(np.diff(rec.t) > 0) and np.all(np.isfinite(rec.axis("torque")))
    capsys.readouterr()
    # an existing recording is never overwritten
    before = sorted(p.name for p in (tmp_path / "hold.cdpr").iterdir())
    assert main(["scenario", "run", "hold", "--record", str(out)]) == 2
    assert "exists already; nothing was overwritten" in " ".join(capsys.readouterr().err.split())
    assert sorted(p.name for p in (tmp_path / "hold.cdpr").iterdir()) == before
    # a scenario without a drive has nothing to record
    assert main(["scenario", "run", "cable_decay", "--record", str(tmp_path / "x")]) == 2
    assert "has no drive to record" in " ".join(capsys.readouterr().err.split())
    assert not (tmp_path / "x.cdpr").exists()
