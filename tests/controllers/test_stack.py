"""The control stack closed around the simulated MiCaRoSi (plant + drive): FK ->
differentiator -> ASTSMC + feed-forward -> tension distribution -> torques."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr.config import load_robot
from cdpr.drivetrain import friction_params_from_effect, sliding_friction
from cdpr.signals import AxisMode, Measurement
from controllers.smc import ASTSMCGains
from controllers.stack import OutputMode, Stack, StackGains, TrajectoryPoint
from drivers.simulated import SimulatedDrive

ROBOT = load_robot("micarosi")
OMEGA = 0.5


def circle(t, p0):
    """The circle (4.33) around the start pose, with its derivatives."""
    a = OMEGA * t - np.pi / 2
    pose = np.r_[p0[0] + 0.15 * np.cos(a), p0[1] + 0.15 + 0.15 * np.sin(a), p0[2], 0, 0, 0]
    vel = np.r_[-0.15 * OMEGA * np.sin(a), 0.15 * OMEGA * np.cos(a), 0, 0, 0, 0]
    acc = np.r_[-0.15 * OMEGA**2 * np.cos(a), -0.15 * OMEGA**2 * np.sin(a), 0, 0, 0, 0]
    return TrajectoryPoint(pose, vel, acc)


def run(stack, drive, seconds, traj):
    p0 = drive.plant.pose0.copy()
    errs, statuses, tensions = [], set(), []
    for k in range(int(seconds / 1e-3)):
        ref = traj(k * 1e-3, p0)
        out = stack.update(drive.read(), ref)
        drive.write(out.command)
        s = drive.plant.state
        errs.append(np.linalg.norm(s.pose[:3] - ref.pose[:3]))
        statuses.add(out.status)
        tensions.append(s.tension)
    return np.array(errs), statuses, np.array(tensions)


def test_stack_tracks_the_circle_in_torque_mode():
    drive = SimulatedDrive(ROBOT)
    drive.start()
    drive.activate()
    errs, statuses, tensions = run(Stack(ROBOT), drive, 3.0, circle)
    assert statuses == {"ok"}
    assert errs[1000:].max() < 2e-4
    assert tensions.min() > ROBOT.tension.min - 1e-6 and tensions.max() < ROBOT.tension.max


def test_the_thesis_differentiator_constant_is_too_slow_here():
    """L = 15 (thesis §4.2.6) lets the loop oscillate on this plant: the default is 100."""
    drive = SimulatedDrive(ROBOT)
    drive.start()
    drive.activate()
    gains = StackGains(astsmc=ASTSMCGains(sample_time=1e-3), differentiator_L=15.0)
    errs, _, _ = run(Stack(ROBOT, gains), drive, 1.5, lambda t, p0: TrajectoryPoint.hold(p0))
    assert errs[-200:].max() > 10 * errs[100:300].max()  # growing


def test_position_mode_commands_virtual_lengths_with_torque_feedforward():
    stack = Stack(ROBOT, StackGains(astsmc=ASTSMCGains(sample_time=1e-3), output=OutputMode.POSITION))
    drive = SimulatedDrive(ROBOT)
    drive.start()
    drive.activate()
    m = drive.read()
    stack.reset(drive.plant.pose0, home_tensions=np.full(ROBOT.m, 40.0))
    out = stack.update(m, TrajectoryPoint.hold(drive.plant.pose0))
    assert out.status == "ok" and set(out.command.modes) == {AxisMode.POSITION}
    # (3.1): shorter than the geometric lengths by the stretch beyond the homing one
    ea = ROBOT.cable.axial_stiffness
    l = stack.kin.lengths(drive.plant.pose0)
    expected = l - l * out.tensions / (ea + out.tensions) + l * 40.0 / (ea + 40.0)
    np.testing.assert_allclose(out.command.setpoints, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out.command.feedforward, stack.rho * out.tensions)


def test_position_mode_sets_the_distributed_tensions_on_elastic_cables():
    """Virtual lengths make a position-mode drive carry the stack's tensions (3.1)."""
    elastic = ROBOT.replace(effects={"cable_elasticity": {}})
    pose = np.r_[0.05, -0.1, 0.85, 0.0, 0.0, 0.0]
    stack = Stack(ROBOT, StackGains(astsmc=ASTSMCGains(sample_time=1e-3), output=OutputMode.POSITION))
    stack.reset(pose)
    drive = SimulatedDrive(elastic, pose=pose + np.r_[0.002, 0, 0, 0, 0, 0], tensions=stack.home_tensions)
    drive.start()
    drive.activate()
    for _ in range(1500):
        out = stack.update(drive.read(), TrajectoryPoint.hold(pose))
        drive.write(out.command)
    s = drive.plant.state
    assert np.abs(s.pose[:3] - pose[:3]).max() < 2e-4
    np.testing.assert_allclose(s.tension, out.tensions, atol=2.0)


def test_inconsistent_lengths_hold_the_last_tensions_without_raising():
    stack = Stack(ROBOT)
    drive = SimulatedDrive(ROBOT)
    drive.start()
    drive.activate()
    good = stack.update(drive.read(), TrajectoryPoint.hold(drive.plant.pose0))
    m = drive.read()
    bad = Measurement(m.t, m.lengths + np.r_[0.2, np.zeros(7)], m.velocities, m.torques, m.motor_angles)
    out = stack.update(bad, TrajectoryPoint.hold(drive.plant.pose0))
    assert out.status == "fk_not_converged"
    np.testing.assert_allclose(out.tensions, good.tensions)
    assert out.command.modes[0] is AxisMode.TORQUE


def test_gains_change_at_the_next_cycle_only():
    stack = Stack(ROBOT)
    drive = SimulatedDrive(ROBOT)
    drive.start()
    drive.activate()
    ref = TrajectoryPoint.hold(drive.plant.pose0)
    stack.update(drive.read(), ref)
    new = StackGains(astsmc=ASTSMCGains(sample_time=1e-3, lam=20.0), differentiator_L=200.0)
    stack.set_gains(new)
    assert stack.gains.differentiator_L == 100.0
    stack.update(drive.read(), ref)
    assert stack.gains is new and np.all(stack.diff.L == 200.0)
    with pytest.raises(ValueError, match="differentiator_L"):
        StackGains(differentiator_L=-1.0)
    with pytest.raises(ValueError, match="StackGains"):
        stack.set_gains("fast")  # type: ignore[arg-type]


def test_axial_damping_stabilises_torque_control_on_elastic_cables():
    """Tension answers torque as an undamped ~60 Hz drum-on-cable oscillator: without the
    drum-mode damping the torque loop loses its cables; with it the circle is tracked."""
    elastic = ROBOT.replace(effects={"cable_elasticity": {}})

    def max_error(c):
        drive = SimulatedDrive(elastic, pose=circle(0.0, np.r_[0.0, -0.15, 0.85]).pose)
        drive.start()
        drive.activate()
        stack = Stack(ROBOT, StackGains(astsmc=ASTSMCGains(sample_time=1e-3), axial_damping=c))
        errs, _, tensions = run(stack, drive, 2.0, lambda t, p0: circle(t, np.r_[0.0, -0.15, 0.85]))
        return errs[500:].max(), tensions.min()

    err_off, fmin_off = max_error(0.0)
    err_on, fmin_on = max_error(150.0)
    assert err_on < 1e-3 and fmin_on > ROBOT.tension.min
    assert err_off > 10 * err_on and fmin_off == 0.0  # cables went slack


def test_drum_inertia_adds_the_torque_that_accelerates_the_drums():
    """First cycle at the reference pose, at rest: sigma = 0, so the controller's acceleration
    is the reference's; the torques differ by -(i / rho) J a (winch (4.30) solved for tau)."""
    p = circle(0.0, np.r_[0.0, -0.15, 0.85])
    acc = np.array([0.4, -0.3, 0.2, 0.5, -0.2, 0.1])
    ref = TrajectoryPoint(p.pose, np.zeros(6), acc)
    lengths = Stack(ROBOT).kin.lengths(p.pose)
    z = np.zeros(ROBOT.m)
    meas = Measurement(t=0.0, lengths=lengths, velocities=z, torques=z, motor_angles=z)
    taus = {}
    for on in (False, True):
        stack = Stack(ROBOT, StackGains(drum_inertia=on))
        stack.reset(p.pose)
        out = stack.update(meas, ref)
        assert out.status == "ok"
        taus[on] = out.command.setpoints
    _, J = Stack(ROBOT).kin.lengths_jacobian(p.pose)
    i = ROBOT.motors.rotor_inertia + ROBOT.drums.inertia  # gear ratio 1
    rho = ROBOT.drums.radius
    # zero orientation: Euler accelerations are the angular accelerations
    np.testing.assert_allclose(taus[True] - taus[False], -(i / rho) * (J @ acc), rtol=1e-9, atol=1e-12)


def homed_drive(plant_robot, stack: Stack, pose) -> SimulatedDrive:
    """The simulated robot ``plant_robot`` homed at ``pose`` under the tensions ``stack`` holds it
    with (``stack`` reset there), started and active."""
    stack.reset(pose)
    drive = SimulatedDrive(plant_robot, pose=pose, tensions=stack.home_tensions)
    drive.start()
    drive.activate()
    return drive


def test_stretch_compensation_recovers_the_true_pose_on_elastic_cables():
    """Hold a pose on the elastic plant while a 20 N load comes on: the encoders see the
    unstretched cable, so the forward kinematics is off by the change of stretch unless the
    stack corrects the lengths with its (filtered) tensions."""
    pose = np.r_[0.05, -0.1, 0.85, 0.0, 0.0, 0.0]
    ev = {"events": [{"start": 0.3, "end": 5.0, "wrench": [15.0, 0.0, -20.0, 0.0, 0.0, 0.0]}]}
    elastic = ROBOT.replace(effects={"cable_elasticity": {}, "external_wrench": ev})

    def fk_error(on: bool) -> float:
        g = StackGains(astsmc=ASTSMCGains(sample_time=1e-3), axial_damping=150.0, stretch_compensation=on)
        stack = Stack(ROBOT, g)
        drive = homed_drive(elastic, stack, pose)
        err = []
        for k in range(1500):
            out = stack.update(drive.read(), TrajectoryPoint.hold(pose))
            drive.write(out.command)
            if k > 1000:
                err.append(np.abs(out.pose - drive.plant.state.pose).max())
        return float(max(err))

    off, on = fk_error(False), fk_error(True)
    assert off > 1e-4  # the change of stretch is visible (m / rad)
    assert on < 0.2 * off, (on, off)


def test_stretched_lengths_are_the_true_cable_lengths_far_from_homing():
    """Along the circle on elastic cables, the encoder lengths with the true tensions give
    the true cable lengths (to the encoder's resolution and the cables' damping force):
    ``(l_enc - s_h)(1 + f / (E S))``.  The first-order form ``l_enc (1 + (f - f_h)/(E S))``
    is off by ``f_h (L - L_h) / (E S)``, tens of micrometres once the cables have moved."""
    elastic = ROBOT.replace(effects={"cable_elasticity": {}})
    g = StackGains(astsmc=ASTSMCGains(sample_time=1e-3), axial_damping=150.0, stretch_compensation=True)
    p0 = np.r_[0.15, -0.145, 0.85, 0.0, 0.0, 0.0]
    stack = Stack(ROBOT, g)
    drive = homed_drive(elastic, stack, p0)
    ea = ROBOT.cable.axial_stiffness
    exact, first_order, moved = [], [], []
    for k in range(4000):
        meas = drive.read()
        s = drive.plant.state
        if k >= 1000 and k % 50 == 0:
            true = stack.kin.lengths(s.pose)
            exact.append(np.abs(stack.stretched_lengths(meas.lengths, s.tension) - true).max())
            old = meas.lengths * (1.0 + (s.tension - stack.home_tensions) / ea)
            first_order.append(np.abs(old - true).max())
            moved.append(np.abs(true - stack.kin.lengths(p0)).max())
        drive.write(stack.update(meas, smooth_circle(k * 1e-3, p0)).command)
    assert max(moved) > 0.1  # the cables travelled
    assert max(exact) < 1e-6, max(exact)
    assert max(first_order) > 20 * max(exact)


def test_feedforward_tensions_take_the_lag_out_of_the_stretch_correction():
    """Along the circle the tensions change by some 10 N/s: the plain 0.1 s low-pass of the
    commanded tensions lags by about 1 N, whose stretch the forward kinematics reads as a
    pose error.  With the feed-forward tensions (only the feedback part low-passed) the
    measured pose is much closer to the true one."""
    elastic = ROBOT.replace(effects={"cable_elasticity": {}})
    p0 = np.r_[0.15, -0.145, 0.85, 0.0, 0.0, 0.0]

    def fk_error(ff: bool) -> tuple[float, float]:
        g = StackGains(
            astsmc=ASTSMCGains(sample_time=1e-3), axial_damping=150.0, stretch_compensation=True,
            stretch_feedforward=ff,
        )  # fmt: skip
        stack = Stack(ROBOT, g)
        drive = homed_drive(elastic, stack, p0)
        pos, rot, statuses = [], [], set()
        for k in range(5000):
            out = stack.update(drive.read(), smooth_circle(k * 1e-3, p0))
            drive.write(out.command)
            statuses.add(out.status)
            if k >= 1500:
                err = out.pose - drive.plant.state.pose
                pos.append(np.abs(err[:3]).max())
                rot.append(np.abs(err[3:]).max())
        assert statuses == {"ok"}
        return float(max(pos)), float(max(rot))

    (pos_lp, rot_lp), (pos_ff, rot_ff) = fk_error(False), fk_error(True)
    assert pos_lp > 2e-5  # the lag is visible: 33 um, 0.009 deg measured
    assert pos_ff < 0.5 * pos_lp, (pos_ff, pos_lp)
    assert rot_ff < 0.7 * rot_lp, (rot_ff, rot_lp)


def test_a_copy_of_the_stack_mid_run_continues_as_the_original_and_keeps_its_own_gains():
    """A planner restarts the loop from snapshots: ``copy.deepcopy`` of a running stack (and
    its drive) gives the same commands as the original from there on, and gains handed to
    the copy do not reach the original (each has its own hand-over lock)."""
    import copy
    import threading

    stack = Stack(ROBOT)
    drive = homed_drive(ROBOT, stack, circle(0.0, np.r_[0.15, -0.145, 0.85]).pose)
    p0 = drive.plant.pose0.copy()
    for k in range(300):
        drive.write(stack.update(drive.read(), smooth_circle(k * 1e-3, p0)).command)
    twin, twin_drive = copy.deepcopy((stack, drive))
    assert twin._lock is not stack._lock and isinstance(twin.ctrl._lock, type(threading.Lock()))
    for k in range(300, 600):
        a = stack.update(drive.read(), smooth_circle(k * 1e-3, p0))
        b = twin.update(twin_drive.read(), smooth_circle(k * 1e-3, p0))
        np.testing.assert_array_equal(a.command.setpoints, b.command.setpoints)
        drive.write(a.command)
        twin_drive.write(b.command)
    twin.set_gains(StackGains(axial_damping=42.0))
    twin.update(twin_drive.read(), smooth_circle(0.6, p0))
    stack.update(drive.read(), smooth_circle(0.6, p0))
    assert twin.gains.axial_damping == 42.0 and stack.gains.axial_damping == 0.0


def test_a_known_external_wrench_is_cancelled_by_the_cables():
    """A 20 N push along x from 0.2 s: told the push, the stack distributes the cancelling
    tensions in the same cycle and the platform barely moves; not told, the ASTSMC has to
    find it (about 2 cm of error with the default gains; its integral then holds the push)."""
    pose = np.r_[0.05, -0.1, 0.85, 0.0, 0.0, 0.0]
    push = np.r_[20.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    ev = {"events": [{"start": 0.2, "end": 5.0, "wrench": push.tolist()}]}
    pushed = ROBOT.replace(effects={"external_wrench": ev})

    def max_error(told: bool) -> tuple[float, float]:
        stack = Stack(ROBOT)
        drive = homed_drive(pushed, stack, pose)
        err = []
        for _ in range(800):
            meas = drive.read()
            known = push if told and meas.t >= 0.2 else None
            out = stack.update(meas, TrajectoryPoint.hold(pose), external_wrench=known)
            drive.write(out.command)
            err.append(np.linalg.norm(drive.plant.state.pose[:3] - pose[:3]))
        return max(err), float(np.abs(stack.ctrl.integral[0]))

    (told, w_told), (blind, w_blind) = max_error(True), max_error(False)
    assert blind > 1e-4 and told < 0.05 * blind, (told, blind)
    assert w_blind > 4.0 and w_told < 0.1 * w_blind  # 20 N / 2.6 kg = 7.7 m/s^2 in the integral
    with pytest.raises(ValueError, match="external_wrench"):
        Stack(ROBOT).update(drive_sample(), TrajectoryPoint.hold(pose), external_wrench=np.ones(5))


def drive_sample() -> Measurement:
    drive = SimulatedDrive(ROBOT)
    drive.start()
    drive.activate()
    return drive.read()


FRICTION = {"viscous": 2e-5, "coulomb": 0.01}  # N m s/rad, N m at the motor
STRIBECK = {**FRICTION, "static": 0.013, "stribeck_velocity": 3.0}  # N m, rad/s


@pytest.mark.parametrize("friction", [FRICTION, STRIBECK], ids=["coulomb", "stribeck"])
def test_friction_feedforward_adds_the_drivetrain_friction_at_the_reference_speed(
    friction: dict[str, float],
) -> None:
    """First cycle at the reference pose: the torques differ by
    -(f_v w + tau(w) tanh(w / omega_w)) with the motor speed w = J v_ref / rho and the
    level tau(w) = tau_c + (tau_s - tau_c) exp(-(|w| / omega_s)^2) (tau_c without a
    Stribeck curve): the plant's friction law (cdpr.drivetrain.sliding_friction) once
    |w| >> omega_w."""
    p = circle(0.0, np.r_[0.0, -0.15, 0.85])
    vel = np.array([0.05, -0.03, 0.02, 0.01, -0.02, 0.03])
    ref = TrajectoryPoint(p.pose, vel, np.zeros(6))
    modelled = ROBOT.replace(effects={"friction": friction})
    lengths = Stack(ROBOT).kin.lengths(p.pose)
    z = np.zeros(ROBOT.m)
    meas = Measurement(t=0.0, lengths=lengths, velocities=z, torques=z, motor_angles=z)
    taus = {}
    for on in (False, True):
        stack = Stack(modelled, StackGains(friction_feedforward=on, friction_width=0.05))
        stack.reset(p.pose)
        out = stack.update(meas, ref)
        assert out.status == "ok"
        taus[on] = out.command.setpoints
    _, J = Stack(ROBOT).kin.lengths_jacobian(p.pose)
    l_dot = J @ vel  # zero orientation: Euler rates are the angular velocity
    w = l_dot / ROBOT.drums.radius
    level = np.full(ROBOT.m, friction["coulomb"])
    if "static" in friction:
        stribeck = np.exp(-((w / friction["stribeck_velocity"]) ** 2))
        extra = (friction["static"] - friction["coulomb"]) * stribeck
        level = level + extra
        assert extra.max() > 1e-3  # the speeds sit on the Stribeck curve
    expect = -(friction["viscous"] * w + level * np.tanh(w / 0.05))
    np.testing.assert_allclose(taus[True] - taus[False], expect, rtol=1e-9, atol=1e-12)
    assert np.abs(expect).max() > 0.009  # the Coulomb level at these speeds
    fast = np.abs(w) > 0.3  # tanh(w / omega_w) = 1 to 1e-5
    assert fast.sum() >= 4
    fp = friction_params_from_effect(friction)
    plant = [
        -sliding_friction(wi, fp.viscous, fp.coulomb, fp.static, fp.stribeck_velocity, 2.0) for wi in w[fast]
    ]
    np.testing.assert_allclose((taus[True] - taus[False])[fast], plant, rtol=1e-4)


def test_friction_feedforward_needs_a_friction_model_in_the_robot_file():
    with pytest.raises(ValueError, match="friction_feedforward.*effects.friction"):
        Stack(ROBOT, StackGains(friction_feedforward=True))
    stack = Stack(ROBOT)
    with pytest.raises(ValueError, match="friction_feedforward"):
        stack.set_gains(StackGains(friction_feedforward=True))
    assert stack.gains.friction_feedforward is False
    with pytest.raises(ValueError, match="friction_width"):
        StackGains(friction_width=0.0)


def test_friction_feedforward_removes_the_error_at_the_drums_reversals():
    """Circle on the plant with Coulomb friction (torque mode): the drums reverse four at a
    time; told the friction, the stack's error there shrinks."""
    rough = ROBOT.replace(effects={"friction": {"coulomb": 0.05, "static": 0.05}})
    modelled = ROBOT.replace(effects={"friction": {"coulomb": 0.05}})

    def worst(on: bool) -> float:
        stack = Stack(modelled, StackGains(friction_feedforward=on))
        drive = homed_drive(rough, stack, circle(0.0, np.r_[0.15, -0.145, 0.85]).pose)
        errs, statuses, _ = run(stack, drive, 6.0, smooth_circle)
        assert statuses == {"ok"}
        return float(errs[2500:].max())

    off, on = worst(False), worst(True)
    assert on < 0.5 * off, (on, off)


def test_stack_runs_on_the_dual_kf_ukf_estimator_instead_of_fk_and_differentiator():
    """Thesis §3.4 in the loop: the estimator supplies pose and rate; the circle is tracked."""
    from controllers.estimation import Estimator

    drive = SimulatedDrive(ROBOT)
    drive.start()
    drive.activate()
    est = Estimator(ROBOT)
    stack = Stack(ROBOT, estimator=est)
    stack.reset(drive.plant.pose0)
    errs, statuses, tensions = run(stack, drive, 2.0, circle)
    assert statuses == {"ok"}
    assert errs[1000:].max() < 1e-3
    assert tensions.min() > ROBOT.tension.min - 1e-6 and tensions.max() < ROBOT.tension.max


def smooth_circle(t, p0):
    """The circle (4.33) whose angular rate ramps from 0 to OMEGA over the first 2 s."""
    T = 2.0
    if t < T:
        s = t / T
        ph, w, wd = (
            OMEGA * T * (s**3 - s**4 / 2),
            OMEGA * (3 * s**2 - 2 * s**3),
            OMEGA * (6 * s - 6 * s**2) / T,
        )
    else:
        ph, w, wd = OMEGA * T / 2 + OMEGA * (t - T), OMEGA, 0.0
    a = ph - np.pi / 2
    pose = np.r_[p0[0] + 0.15 * np.cos(a), p0[1] + 0.15 + 0.15 * np.sin(a), p0[2], 0, 0, 0]
    vel = np.r_[-0.15 * w * np.sin(a), 0.15 * w * np.cos(a), 0, 0, 0, 0]
    acc = np.r_[
        -0.15 * (wd * np.sin(a) + w * w * np.cos(a)), 0.15 * (wd * np.cos(a) - w * w * np.sin(a)), 0, 0, 0, 0
    ]
    return TrajectoryPoint(pose, vel, acc)


def test_friction_compensation_adapts_in_position_mode_and_stays_bounded():
    from controllers.friction import FrictionCompensationGains

    robot = ROBOT.replace(effects={"cable_elasticity": {}, "friction": {"coulomb": 0.05, "static": 0.06}})
    results = {}
    for name, fc in (("off", None), ("on", FrictionCompensationGains(lambda1=20.0))):
        drive = SimulatedDrive(robot)
        drive.start()
        drive.activate()
        stack = Stack(robot, StackGains(output=OutputMode.POSITION, friction=fc))
        stack.reset(drive.plant.pose0)
        errs, statuses, _ = run(stack, drive, 4.0, smooth_circle)
        results[name] = (errs, statuses, None if stack.fc is None else stack.fc.kc)
    errs_on, st_on, kc = results["on"]
    assert st_on == {"ok"} and results["off"][1] == {"ok"}
    cap = 0.1 * min(mo.standstill_torque for mo in robot.motor_list)
    assert kc is not None and kc.max() > 0.01 and np.all((kc >= 0) & (kc <= cap + 1e-12))
    # on this plant the compensation neither helps nor harms the task-space tracking much
    assert errs_on[2000:].max() < 1.25 * results["off"][0][2000:].max()


def test_friction_compensation_is_inactive_in_torque_mode_and_retuning_keeps_the_estimate():
    from controllers.friction import FrictionCompensationGains

    drive = SimulatedDrive(ROBOT)
    drive.start()
    drive.activate()
    meas = drive.read()
    p0 = drive.plant.pose0
    plain, with_fc = Stack(ROBOT), Stack(ROBOT, StackGains(friction=FrictionCompensationGains()))
    for s in (plain, with_fc):
        s.reset(p0)
    for k in range(20):
        ref = smooth_circle(0.5 + k * 1e-3, p0)
        a, b = plain.update(meas, ref), with_fc.update(meas, ref)
        np.testing.assert_array_equal(a.command.setpoints, b.command.setpoints)
        assert b.friction_kc is None
    pos = Stack(ROBOT, StackGains(output=OutputMode.POSITION, friction=FrictionCompensationGains()))
    pos.reset(p0)
    assert pos.fc is not None
    pos.fc._kc[:] = 0.02
    pos.set_gains(StackGains(output=OutputMode.POSITION, friction=FrictionCompensationGains(lambda1=5.0)))
    out = pos.update(meas, TrajectoryPoint.hold(p0))
    assert pos.fc.gains.lambda1 == 5.0 and out.friction_kc is not None
    np.testing.assert_allclose(out.friction_kc, 0.02)  # the estimate carried over the retune
    pos.set_gains(StackGains(output=OutputMode.POSITION))
    assert pos.update(meas, TrajectoryPoint.hold(p0)).friction_kc is None
