"""The simulated drive: lifecycle, cascade modes, actuation channel (4.31), faults, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr.config import load_robot
from cdpr.kinematics import cable_lengths, jacobian
from cdpr.plant import PlantParams
from drivers.base import AxisMode, Command, Lifecycle, Measurement, WriteStatus
from drivers.simulated import CascadeGains, Fault, SimulatedDrive

MICAROSI = load_robot("micarosi")
TC = MICAROSI.sample_times.control
ACTUATION = {"actuation": {"dead_time": 0.006, "lag": 0.00057665}}  # thesis (4.31)


def running(robot=MICAROSI, **kw) -> tuple[SimulatedDrive, Measurement]:
    """A started and activated drive and its initial sample."""
    d = SimulatedDrive(robot, **kw)
    d.start()
    d.activate()
    return d, d.read()


def run(d: SimulatedDrive, n: int, cmd: Command | None = None) -> list[Measurement]:
    out = []
    for _ in range(n):
        if cmd is not None:
            assert d.write(cmd) is WriteStatus.OK
        out.append(d.read())
    return out


def hold_cmd(d: SimulatedDrive, lengths) -> Command:
    return Command.uniform(AxisMode.POSITION, lengths, d.plant.hold_torques)


def z_speed_cmd(d: SimulatedDrive, vz: float) -> Command:
    """Cable speeds of a platform moving up at ``vz`` m/s (consistent for rigid cables)."""
    v = jacobian(d.plant.state.pose, MICAROSI) @ np.array([0.0, 0.0, vz, 0.0, 0.0, 0.0])
    return Command.uniform(AxisMode.VELOCITY, v, d.plant.hold_torques)


# -- gains ---------------------------------------------------------------------------------
def test_gains_from_inertia_and_reflected_mass():
    g = CascadeGains.for_robot(MICAROSI, bandwidth_hz=120.0)
    rho = 0.019575
    j_eff = 1.2e-4 + 3.1e-5 + rho**2 * 2.6
    w = 2 * math.pi * 120.0
    np.testing.assert_allclose(g.kv, j_eff * w)
    np.testing.assert_allclose(g.kp, w / 5)
    np.testing.assert_allclose(g.ti, 20.0 / w)
    g2 = CascadeGains.for_robot(PlantParams.from_robot(MICAROSI), bandwidth_hz=120.0)
    np.testing.assert_allclose(g2.kv, g.kv)
    with pytest.raises(ValueError):
        CascadeGains.for_robot(MICAROSI, bandwidth_hz=0.0)
    with pytest.raises(ValueError):
        CascadeGains(kp=1.0, kv=-1.0, ti=1.0)
    assert not g.kv.flags.writeable


# -- lifecycle -----------------------------------------------------------------------------
def test_lifecycle_refuses_and_raises():
    d = SimulatedDrive(MICAROSI)
    cmd = Command.uniform(AxisMode.POSITION, d.plant.home_lengths)
    assert d.state is Lifecycle.CONFIGURED
    with pytest.raises(RuntimeError):
        d.read()
    assert d.write(cmd) is WriteStatus.REFUSED
    with pytest.raises(RuntimeError):
        d.activate()
    d.start()
    assert d.state is Lifecycle.INACTIVE
    m0 = d.read()
    assert m0.t == 0.0 and m0.fresh.all() and m0.fresh.shape == (8,)
    np.testing.assert_allclose(m0.lengths, d.plant.home_lengths)
    assert d.read().t == pytest.approx(TC)
    assert d.write(cmd) is WriteStatus.REFUSED
    d.activate()
    assert d.state is Lifecycle.ACTIVE
    assert d.write(cmd) is WriteStatus.OK
    d.deactivate()
    assert d.state is Lifecycle.INACTIVE
    assert d.write(cmd) is WriteStatus.REFUSED
    d.stop()
    assert d.state is Lifecycle.STOPPED
    assert d.write(cmd) is WriteStatus.REFUSED
    with pytest.raises(RuntimeError):
        d.read()
    assert not d.health().ok


def test_invalid_commands_are_not_applied():
    d, m0 = running()
    twin, _ = running()
    m = d.m
    bad = [
        Command.uniform(AxisMode.POSITION, np.zeros(m - 1)),
        Command((AxisMode.POSITION,) * (m - 1), np.zeros(m)),
        Command.uniform(AxisMode.POSITION, np.full(m, np.nan)),
        Command.uniform(AxisMode.TORQUE, np.r_[np.zeros(m - 1), np.inf]),
        Command.uniform(AxisMode.POSITION, m0.lengths, np.full(m, np.nan)),
        Command((8,) * m, np.zeros(m)),  # type: ignore[arg-type]  # not AxisMode values
        Command((AxisMode.TORQUE,) * m, np.array(["0.1", "x"] * (m // 2))),  # not numbers
        Command.uniform(AxisMode.POSITION, m0.lengths, [None] * m),  # type: ignore[arg-type]
        Command((AxisMode.TORQUE,) * m, np.full(m, 0.1 + 1e-3j)),  # complex: not a torque
    ]
    for k in range(20):
        assert d.write(bad[k % len(bad)]) is WriteStatus.INVALID
        a, b = d.read(), twin.read()
        np.testing.assert_array_equal(a.lengths, b.lengths)
    np.testing.assert_array_equal(d.plant.state.pose, twin.plant.state.pose)
    assert np.abs(d.read().lengths - m0.lengths).max() < 1e-9


@pytest.mark.parametrize("how", ["step_raises", "nan_measurement"])
def test_plant_error_gives_fault_state_not_exception(monkeypatch, how):
    d, _ = running()
    good = run(d, 5)[-1]
    plant = d.plant
    if how == "step_raises":

        def boom(*a, **k):
            raise FloatingPointError("diverged")

        for name in ("step", "step_internal"):  # the whole period, or the cascade's steps
            monkeypatch.setattr(plant, name, boom)
    else:
        real = plant.measure

        def nan_measure():
            pm = real()
            pm.cable_length[3] = np.nan
            return pm

        monkeypatch.setattr(plant, "measure", nan_measure)
    meas = d.read()  # must not raise
    assert d.state is Lifecycle.FAULT
    assert meas.t == good.t and not meas.fresh.any()
    np.testing.assert_array_equal(meas.lengths, good.lengths)
    h = d.health()
    assert not h.ok and h.state is Lifecycle.FAULT
    assert any("drive fault" in e for e in h.events)
    assert d.write(hold_cmd(d, good.lengths)) is WriteStatus.REFUSED
    assert d.read().t == good.t  # frozen
    with pytest.raises(RuntimeError):
        d.activate()
    monkeypatch.undo()
    d.reset_fault()
    assert d.state is Lifecycle.INACTIVE
    assert d.read().t > good.t
    assert d.health().ok


# -- modes ---------------------------------------------------------------------------------
def test_holds_without_command():
    d, m0 = running()
    pose0 = d.plant.state.pose
    ms = run(d, 1000)
    assert np.abs(d.plant.state.pose - pose0).max() < 1e-4
    assert np.abs(ms[-1].lengths - m0.lengths).max() < 1e-4
    np.testing.assert_allclose(ms[-1].torques, d.plant.hold_torques, atol=1e-3)
    assert ms[-1].t == pytest.approx(1.0)


def test_inactive_holds_the_platform():
    d = SimulatedDrive(MICAROSI)
    d.start()
    pose0 = d.plant.state.pose
    run(d, 300)
    assert np.abs(d.plant.state.pose - pose0).max() < 1e-4
    assert np.all(d.plant.state.tension > 1.0)  # nothing slack, nothing fell


def test_position_step_settles():
    d, m0 = running()
    pose0 = d.plant.state.pose
    target = pose0 + np.array([0.0, 0.0, 0.005, 0.0, 0.0, 0.0])
    l_sp = cable_lengths(target, MICAROSI)
    ms = run(d, 500, hold_cmd(d, l_sp))
    assert np.abs(ms[-1].lengths - l_sp).max() < 2e-4
    assert d.plant.state.pose[2] - pose0[2] == pytest.approx(0.005, abs=5e-4)
    assert np.abs(d.plant.state.pose[[0, 1]] - pose0[[0, 1]]).max() < 5e-4
    assert ms[-1].t == pytest.approx(0.5)


def test_velocity_mode_integrates_speed():
    d, m0 = running()
    cmd = z_speed_cmd(d, 0.002)
    ms = run(d, 500, cmd)
    # the first period only starts the motion (the command acts from the next read)
    dl = ms[-1].lengths - ms[0].lengths
    np.testing.assert_allclose(dl, cmd.setpoints * 0.499, rtol=0.03)
    np.testing.assert_allclose(ms[-1].velocities, cmd.setpoints, rtol=0.03)
    assert d.plant.state.pose[2] - d.plant.pose0[2] == pytest.approx(0.002 * 0.5, rel=0.05)


def test_torque_mode_winds_in():
    d, m0 = running()
    tau = d.plant.hold_torques.copy()
    tau[0] += 0.3
    ms = run(d, 100, Command.uniform(AxisMode.TORQUE, tau))
    assert ms[-1].lengths[0] < m0.lengths[0] - 1e-3
    np.testing.assert_allclose(ms[-1].torques, tau)


# -- actuation, thesis (4.31) ----------------------------------------------------------------
def test_without_actuation_effect_the_response_is_one_period():
    d, m0 = running()
    target = d.plant.state.pose + np.array([0.0, 0.0, 0.0005, 0.0, 0.0, 0.0])
    ms = run(d, 3, hold_cmd(d, cable_lengths(target, MICAROSI)))
    assert np.abs(ms[0].lengths - m0.lengths).max() > 1e-6


def test_actuation_dead_time_and_lag():
    robot = MICAROSI.replace(effects=ACTUATION)
    d, m0 = running(robot)
    target = d.plant.state.pose + np.array([0.0, 0.0, 0.0005, 0.0, 0.0, 0.0])
    ms = run(d, 10, hold_cmd(d, cable_lengths(target, robot)))
    moved = np.array([np.abs(m.lengths - m0.lengths).max() for m in ms])
    # ms[k] is the sample (k + 1) periods after the write: nothing before 6 ms
    assert np.all(moved[:5] < 1e-12)
    assert moved[5] > 1e-5


def test_actuation_cross_correlation_peaks_at_dead_time():
    robot = MICAROSI.replace(effects=ACTUATION)
    d, m0 = running(robot)
    pose0 = d.plant.state.pose
    rng = np.random.default_rng(7)
    n = 600
    pose = pose0.copy()
    sp = np.empty((n, d.m))
    meas = np.empty((n + 1, d.m))
    meas[0] = m0.lengths
    for k in range(n):
        # random-binary increments of a consistent pose (rigid cables), pulled back to pose0
        pose = pose.copy()
        pose[:3] += rng.choice([-1.0, 1.0], size=3) * 2e-5 + 0.02 * (pose0[:3] - pose[:3])
        sp[k] = cable_lengths(pose, robot)
        assert d.write(hold_cmd(d, sp[k])) is WriteStatus.OK
        meas[k + 1] = d.read().lengths
    dsp = np.diff(np.vstack([m0.lengths, sp]), axis=0)  # increment written at cycle k
    dml = np.diff(meas, axis=0)  # dml[k]: increment seen (k + 1) periods after write 0
    lags = np.arange(1, 15)
    cc = np.array([np.sum(dsp[: n - lag] * dml[lag - 1 : n - 1]) for lag in lags])
    peak = int(lags[np.argmax(cc)])
    assert abs(peak - 6) <= 1, (peak, cc / cc.max())
    assert np.all(cc[lags < 5] < 0.2 * cc.max())


# -- faults --------------------------------------------------------------------------------
def test_fault_validation():
    with pytest.raises(ValueError):
        Fault("melted", axis=0)  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        Fault("stale")  # needs an axis
    with pytest.raises(ValueError):
        Fault("slack_cable", axis=0, magnitude=0.0)
    with pytest.raises(ValueError):
        Fault("stale", axis=0, duration=0.0)
    d = SimulatedDrive(MICAROSI)
    with pytest.raises(ValueError):
        d.inject(Fault("stale", axis=8))
    Fault("dropped")  # no axis needed


def test_stale_axis_repeats_previous_sample():
    d, _ = running()
    d.inject(Fault("stale", axis=2, start=0.010, duration=0.005))
    ms = run(d, 30, z_speed_cmd(d, 0.01))
    for prev, m in zip(ms, ms[1:], strict=False):
        if 0.010 - 1e-9 <= m.t < 0.015 - 1e-9:
            assert not m.fresh[2] and m.fresh[[0, 1, 3, 4, 5, 6, 7]].all()
            assert m.lengths[2] == prev.lengths[2] and m.motor_angles[2] == prev.motor_angles[2]
            assert m.lengths[3] != prev.lengths[3]
        else:
            assert m.fresh.all()
            assert m.lengths[2] != prev.lengths[2]
    events = d.health().events
    assert any("begins: stale on axis 2" in e for e in events)
    assert any("ends: stale on axis 2" in e for e in events)


def test_stale_axis_reported_in_health():
    d, _ = running()
    d.inject(Fault("stale", axis=1, start=0.002))
    run(d, 5)
    h = d.health()
    assert not h.ok and not h.axis_ok[1] and h.axis_ok[0]


def test_dropped_read_repeats_whole_measurement():
    d, _ = running()
    d.inject(Fault("dropped", start=0.005, duration=0.003))
    ms = run(d, 12, z_speed_cmd(d, 0.01))
    ts = [m.t for m in ms]
    dropped = [m for m in ms if not m.fresh.any()]
    assert len(dropped) == 3
    for m in dropped:
        assert m.t == pytest.approx(0.004) and m.imu is None
        np.testing.assert_array_equal(m.lengths, ms[3].lengths)
    assert ts[8] == pytest.approx(0.009)  # the clock went on
    assert ms[8].lengths[0] != ms[3].lengths[0]


def test_frozen_encoder_is_silent():
    d, _ = running()
    d.inject(Fault("frozen_encoder", axis=4, start=0.02))
    ms = run(d, 20)
    angle_true0 = d.plant.state.motor_angle[4]
    ms += run(d, 100, z_speed_cmd(d, 0.01))
    frozen = [m for m in ms if m.t >= 0.02 - 1e-9]
    assert all(m.fresh.all() for m in frozen)
    assert all(m.lengths[4] == frozen[0].lengths[4] for m in frozen)
    assert abs(d.plant.state.motor_angle[4] - angle_true0) > 1e-2  # the axis really moved
    assert abs(ms[-1].lengths[3] - ms[-30].lengths[3]) > 1e-4  # other axes report the motion
    h = d.health()
    assert h.ok  # the drive does not notice
    assert any("frozen_encoder" in e for e in h.events)


def test_encoder_spike_is_one_sample():
    d, _ = running()
    d.inject(Fault("encoder_spike", axis=6, start=0.010, magnitude=0.003))
    ms = run(d, 20)
    jump = np.array([m.lengths[6] - ms[0].lengths[6] for m in ms])
    k = int(np.argmax(np.abs(jump)))
    assert ms[k].t == pytest.approx(0.010)
    assert jump[k] == pytest.approx(0.003, abs=1e-9)
    assert np.abs(np.delete(jump, k)).max() < 1e-9
    assert ms[k].motor_angles[6] == pytest.approx(ms[k - 1].motor_angles[6] - 0.003 / 0.019575)


@pytest.mark.parametrize(
    "fault",
    [
        Fault("slack_cable", axis=3, start=0.01, magnitude=0.02),
        Fault("broken_cable", axis=3, start=0.01),
    ],
)
def test_slack_and_broken_cable(fault):
    d, _ = running()
    d.inject(fault)
    run(d, 8)
    assert d.plant.state.tension[3] > 1.0
    run(d, 50)
    s = d.plant.state
    assert s.tension[3] == 0.0 and s.slack[3]
    assert np.all(np.isfinite(s.pose)) and d.state is Lifecycle.ACTIVE
    assert any(f"begins: {fault.kind} on axis 3" in e for e in d.health().events)


def test_torque_saturation_limits_and_restores():
    d, _ = running()
    d.inject(Fault("torque_saturation", axis=0, start=0.01, duration=0.05, magnitude=0.2))
    ms = run(d, 600)
    during = [m for m in ms if 0.0105 < m.t < 0.06]
    assert len(during) == 49
    assert all(abs(m.torques[0]) <= 0.2 + 1e-12 for m in during)
    assert np.abs(ms[5].torques[0]) > 0.5  # before: the axis held with ~1 N m
    # the platform sagged onto the other cables; after the limit is lifted the axis
    # takes its share again (through a slack-taut transient of the rigid cables)
    after = ms[-1]
    assert after.torques[0] > 0.5
    assert np.all(d.plant.state.tension > 0.0)
    events = d.health().events
    assert any("begins: torque_saturation" in e for e in events)
    assert any("ends: torque_saturation" in e for e in events)


def test_torque_saturation_flags_the_axis():
    d, _ = running()
    d.inject(Fault("torque_saturation", axis=5, start=0.0, magnitude=0.1))
    run(d, 3)
    h = d.health()
    assert not h.ok and not h.axis_ok[5]


# -- determinism ---------------------------------------------------------------------------
def _trace(robot, seed: int, n: int = 150) -> np.ndarray:
    d, m0 = running(robot, seed=seed)
    cmd = z_speed_cmd(d, 0.005)
    return np.array([m0.lengths] + [m.lengths for m in run(d, n, cmd)])


def test_deterministic_and_seed_only_matters_for_noise():
    a, b = _trace(MICAROSI, 0), _trace(MICAROSI, 0)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, _trace(MICAROSI, 1))  # no noise configured
    noisy = MICAROSI.replace(effects={"encoder": {"noise_std": 1e-5}})
    na, nb, nc = _trace(noisy, 0), _trace(noisy, 0), _trace(noisy, 1)
    np.testing.assert_array_equal(na, nb)
    diff = np.abs(na - nc)
    assert diff.max() > 0
    assert diff.max() < 1e-4  # noise-sized: rho * 1e-5 rad ~ 0.2 um per sample, plus the loop's reaction
    np.testing.assert_allclose(na, a, atol=1e-4)


def test_torque_mode_has_its_own_dead_time():
    """(4.31) is the position path; a torque step arrives after ``torque_dead_time``."""
    eff = {"actuation": {"dead_time": 0.006, "lag": 0.0, "torque_dead_time": 0.002, "torque_lag": 0.0}}
    d, _ = running(MICAROSI.replace(effects=eff))
    hold = d.plant.hold_torques.copy()
    run(d, 20, Command.uniform(AxisMode.TORQUE, hold))  # settle in torque mode
    applied = []
    step = hold + 0.05
    for _ in range(6):
        assert d.write(Command.uniform(AxisMode.TORQUE, step)) is WriteStatus.OK
        applied.append(d.read().torques.copy())
    moved = [float(np.abs(a - hold).max()) for a in applied]
    # period 1 of the 2 ms is the write -> sample exchange: the step acts in the 2nd period
    assert moved[0] < 1e-12 and moved[1] > 0.04, moved
    with pytest.raises(ValueError, match="torque_dead_time"):
        SimulatedDrive(MICAROSI.replace(effects={"actuation": {"torque_dead_time": -1.0}}))


# -- prepare: the next period simulated after the write --------------------------------------
def _closed_loop(prepare: bool, n: int, deactivate_at: int | None = None) -> np.ndarray:
    """Lengths read by a loop in the real-time loop's order (lifecycle calls, read, write,
    then :meth:`SimulatedDrive.prepare` when asked) under a position ramp."""
    d, meas = running(MICAROSI.replace(effects=ACTUATION))
    lengths = []
    for k in range(n):
        if k == deactivate_at:
            d.deactivate()
        meas = d.read()
        lengths.append(meas.lengths)
        d.write(hold_cmd(d, meas.lengths - 1e-4 * np.sign(np.arange(MICAROSI.m) % 2 - 0.5)))
        if prepare:
            d.prepare()
            d.prepare()  # a second call before the read does nothing
    return np.array(lengths)


def test_prepare_gives_the_same_samples_as_a_plain_read():
    ref, got = _closed_loop(False, 300), _closed_loop(True, 300)
    np.testing.assert_array_equal(got, ref)  # bit-identical: the same integration, earlier
    assert np.abs(ref[-1] - ref[0]).max() > 1e-3  # the ramp moved the cables


def test_a_prepared_period_is_the_commanded_one_even_when_the_drive_deactivates_after_it():
    """A deactivate between the prepare and the read acts from the next period on (as on a
    real robot: the period after the write already happened under the command)."""
    moving = _closed_loop(True, 60)
    prep, plain = _closed_loop(True, 60, deactivate_at=50), _closed_loop(False, 60, deactivate_at=50)
    np.testing.assert_array_equal(prep[:51], moving[:51])  # sample 50: the ramp's period
    assert not np.array_equal(plain[50], moving[50])  # a plain read: the hold acts on it already
    assert not np.array_equal(prep[51], moving[51])  # the hold acts from the next period
    np.testing.assert_array_equal(plain[:50], moving[:50])


def test_prepare_does_nothing_outside_the_measuring_states():
    d = SimulatedDrive(MICAROSI)
    d.prepare()  # configured: nothing to simulate
    with pytest.raises(RuntimeError, match="not measuring"):
        d.read()
    d.start()
    assert d.read().t == 0.0
    d.prepare()
    assert d.read().t == pytest.approx(TC)
    d.stop()
    d.prepare()
    with pytest.raises(RuntimeError, match="not measuring"):
        d.read()
