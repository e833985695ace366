"""The CiA 402 profile without a bus: state machine, statusword, scaling (4.32), PDO layouts, bus budget."""

from __future__ import annotations

import math

import numpy as np
import pytest
from canopen.profiles.p402 import State402

from drivers.base import AxisMode
from drivers.cia402 import (
    CLASSIC_LAYOUT,
    FD_LAYOUT,
    MODE_CODES,
    AxisScaling,
    BusBudgetError,
    Cw,
    DriveConfigError,
    DriveStateMachine,
    PdoEntry,
    PdoLayout,
    State,
    bus_load,
    check_bus_budget,
    classic_frame_bits,
    decode_statusword,
    encode_statusword,
    fd_frame_time,
    max_axes_per_bus,
    max_rate,
    next_controlword,
    plan_buses,
)

_CANOPEN_NAMES = {
    State.NOT_READY_TO_SWITCH_ON: "NOT READY TO SWITCH ON",
    State.SWITCH_ON_DISABLED: "SWITCH ON DISABLED",
    State.READY_TO_SWITCH_ON: "READY TO SWITCH ON",
    State.SWITCHED_ON: "SWITCHED ON",
    State.OPERATION_ENABLED: "OPERATION ENABLED",
    State.QUICK_STOP_ACTIVE: "QUICK STOP ACTIVE",
    State.FAULT_REACTION_ACTIVE: "FAULT REACTION ACTIVE",
    State.FAULT: "FAULT",
}


def test_statusword_patterns_agree_with_the_canopen_package():
    for state, name in _CANOPEN_NAMES.items():
        mask, value = State402.SW_MASK[name]
        for follows in (False, True):
            sw = encode_statusword(state, follows=follows, warning=follows)
            assert sw & mask == value, (state, hex(sw))
            assert decode_statusword(sw) is state
    assert encode_statusword(State.OPERATION_ENABLED) == 0x0237  # remote, voltage, quick stop off, 0x27
    assert encode_statusword(State.OPERATION_ENABLED, follows=True) == 0x1237
    assert encode_statusword(State.QUICK_STOP_ACTIVE) & 0x20 == 0  # bit 5 low = quick stop active
    assert decode_statusword(0x0001) is None  # no valid pattern


def test_controlword_commands_are_the_profile_values():
    pairs = [
        (Cw.SHUTDOWN, "READY TO SWITCH ON"),
        (Cw.SWITCH_ON, "SWITCHED ON"),
        (Cw.ENABLE_OPERATION, "OPERATION ENABLED"),
        (Cw.QUICK_STOP, "QUICK STOP ACTIVE"),
        (Cw.DISABLE_VOLTAGE, "DISABLE VOLTAGE"),
        (Cw.FAULT_RESET, "SWITCH ON DISABLED"),
    ]
    for st, name in pairs:
        assert State402.CW_COMMANDS_CODE[name] == int(st)
    assert MODE_CODES == {AxisMode.POSITION: 8, AxisMode.VELOCITY: 9, AxisMode.TORQUE: 10}


def walked(*cws: int) -> DriveStateMachine:
    sm = DriveStateMachine()
    sm.initialise()
    for cw in cws:
        sm.controlword(cw)
    return sm


def test_state_machine_takes_every_transition_of_the_profile():
    sm = walked()
    assert sm.state is State.SWITCH_ON_DISABLED
    steps = [
        (Cw.SHUTDOWN, State.READY_TO_SWITCH_ON, [2]),
        (Cw.SWITCH_ON, State.SWITCHED_ON, [3]),
        (Cw.ENABLE_OPERATION, State.OPERATION_ENABLED, [4]),
        (Cw.SWITCH_ON, State.SWITCHED_ON, [5]),  # disable operation
        (Cw.SHUTDOWN, State.READY_TO_SWITCH_ON, [6]),
        (Cw.DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED, [7]),
        (Cw.SHUTDOWN, State.READY_TO_SWITCH_ON, [2]),
        (Cw.ENABLE_OPERATION, State.OPERATION_ENABLED, [3, 4]),  # switch on + enable operation
        (Cw.SHUTDOWN, State.READY_TO_SWITCH_ON, [8]),
        (Cw.QUICK_STOP, State.SWITCH_ON_DISABLED, [7]),
        (Cw.SHUTDOWN, State.READY_TO_SWITCH_ON, [2]),
        (Cw.SWITCH_ON, State.SWITCHED_ON, [3]),
        (Cw.DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED, [10]),
        (Cw.SHUTDOWN, State.READY_TO_SWITCH_ON, [2]),
        (Cw.ENABLE_OPERATION, State.OPERATION_ENABLED, [3, 4]),
        (Cw.DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED, [9]),
        (Cw.SHUTDOWN, State.READY_TO_SWITCH_ON, [2]),
        (Cw.ENABLE_OPERATION, State.OPERATION_ENABLED, [3, 4]),
        (Cw.QUICK_STOP, State.QUICK_STOP_ACTIVE, [11]),
        (Cw.ENABLE_OPERATION, State.OPERATION_ENABLED, [16]),
        (Cw.QUICK_STOP, State.QUICK_STOP_ACTIVE, [11]),
        (Cw.DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED, [12]),
    ]
    for cw, state, taken in steps:
        assert sm.controlword(int(cw)) == taken, (cw, sm.state)
        assert sm.state is state
    # commands that have no transition from a state do nothing
    assert sm.controlword(int(Cw.ENABLE_OPERATION)) == [] and sm.state is State.SWITCH_ON_DISABLED
    assert sm.controlword(int(Cw.SWITCH_ON)) == [] and sm.state is State.SWITCH_ON_DISABLED


def test_fault_and_fault_reset_on_the_rising_edge_only():
    sm = walked(Cw.SHUTDOWN, Cw.SWITCH_ON, Cw.ENABLE_OPERATION)
    sm.fault()
    assert sm.state is State.FAULT and sm.transitions[-2:] == [13, 14]
    assert sm.controlword(int(Cw.ENABLE_OPERATION)) == [] and sm.state is State.FAULT
    assert sm.controlword(int(Cw.FAULT_RESET)) == [15] and sm.state is State.SWITCH_ON_DISABLED
    sm = walked(Cw.FAULT_RESET)  # bit 7 already high when the fault comes: no edge
    sm.fault()
    assert sm.controlword(int(Cw.FAULT_RESET)) == [] and sm.state is State.FAULT
    assert sm.controlword(0) == [] and sm.controlword(int(Cw.FAULT_RESET)) == [15]


@pytest.mark.parametrize(
    "target", [State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON, State.SWITCHED_ON, State.OPERATION_ENABLED]
)
def test_next_controlword_reaches_every_target_from_every_state(target):
    starts = {
        State.SWITCH_ON_DISABLED: (),
        State.READY_TO_SWITCH_ON: (Cw.SHUTDOWN,),
        State.SWITCHED_ON: (Cw.SHUTDOWN, Cw.SWITCH_ON),
        State.OPERATION_ENABLED: (Cw.SHUTDOWN, Cw.SWITCH_ON, Cw.ENABLE_OPERATION),
        State.QUICK_STOP_ACTIVE: (Cw.SHUTDOWN, Cw.SWITCH_ON, Cw.ENABLE_OPERATION, Cw.QUICK_STOP),
        State.FAULT: (),
    }
    for start, cws in starts.items():
        sm = walked(*cws)
        if start is State.FAULT:
            sm.fault()
        assert sm.state is start
        for _ in range(5):
            cw = next_controlword(sm.state, target)
            if cw is None:
                break
            sm.controlword(cw)
        assert sm.state is target, (start, target, sm.state)
    assert next_controlword(State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE) == Cw.QUICK_STOP
    assert next_controlword(State.FAULT_REACTION_ACTIVE, State.SWITCHED_ON) is None


def scaling(m: int = 2, cpr: int = 2**20) -> AxisScaling:
    return AxisScaling(np.full(m, cpr), np.full(m, 0.019575), np.full(m, 3.2), np.array([1.3, 1.25])[:m])


def test_scaling_of_positions_velocities_and_torques():
    sc = scaling()
    q = 2 * math.pi / 2**20
    assert sc.length_quantum == pytest.approx(0.019575 * q)
    # counts -> length: winding in (positive counts) shortens the cable
    np.testing.assert_allclose(sc.lengths([0, 2**20]), [1.3, 1.25 - 2 * math.pi * 0.019575])
    lengths = np.array([1.2345678, 1.1])
    np.testing.assert_allclose(
        sc.lengths(sc.position_counts(lengths)), lengths, atol=sc.length_quantum[0] / 2
    )
    v = np.array([0.05, -0.2])
    np.testing.assert_allclose(sc.velocities(sc.velocity_counts(v)), v, atol=0.019575 * q)
    assert sc.velocity_counts([0.05, 0.0])[0] < 0  # paying out = motor turning backwards
    # torques in per mille of M0; (4.32): tau* = f r_D / M0 * 1000
    assert sc.torque_per_mille([1.0, -3.2]).tolist() == [312, -1000]
    np.testing.assert_allclose(sc.torques([312, 1000]), [0.9984, 3.2])
    f = np.array([100.0, 163.5])
    np.testing.assert_array_equal(sc.force_per_mille(f), np.rint(f * 0.019575 / 3.2 * 1000))
    assert sc.force_per_mille(f).tolist() == [612, 1000]


def test_scaling_refuses_what_does_not_fit_the_objects():
    sc = scaling()
    with pytest.raises(ValueError, match="torque"):
        sc.torque_per_mille([3.2 * 33, 0.0])  # 33 000 per mille > INTEGER16
    with pytest.raises(ValueError, match="not finite"):
        sc.position_counts([np.nan, 1.0])
    with pytest.raises(ValueError, match="outside"):
        sc.velocity_counts([1e6, 0.0])
    with pytest.raises(DriveConfigError, match="rated_torque must be > 0"):
        AxisScaling(np.full(2, 2**20), np.full(2, 0.02), np.array([3.2, 0.0]), np.ones(2))
    with pytest.raises(DriveConfigError, match="differ in length"):
        AxisScaling(np.full(3, 2**20), np.full(2, 0.02), np.full(2, 3.2), np.ones(2))


def test_classic_frame_bits_with_worst_case_stuffing():
    # Davis et al. 2007, eq. (3): 11-bit identifiers 55 + 10 n bits up to rounding, 29-bit longer
    assert [classic_frame_bits(n) for n in range(9)] == [55, 65, 75, 85, 95, 105, 115, 125, 135]
    assert classic_frame_bits(8, extended_id=True) == 160
    assert classic_frame_bits(0, extended_id=True) == 80
    with pytest.raises(ValueError):
        classic_frame_bits(9)
    # CAN FD: a 16-byte frame at 1/5 Mbit/s is well under twice a classic 8-byte one
    t16 = fd_frame_time(16, 1e6, 5e6)
    assert 60e-6 < t16 < 80e-6 and fd_frame_time(64, 1e6, 5e6) > fd_frame_time(32, 1e6, 5e6) > t16
    with pytest.raises(ValueError):
        fd_frame_time(13, 1e6, 5e6)


def test_bus_load_of_the_classic_layout():
    assert [e.bits for e in CLASSIC_LAYOUT.rpdos[0]] == [16, 32, 16]
    ld = bus_load(8, 1000)
    assert ld.frames_per_cycle == 33  # SYNC + 8 x (2 RPDO + 2 TPDO)
    # per axis 135 + 125 (7-byte RPDO2) + 135 + 105 (5-byte TPDO2) bits, SYNC 55 bits
    assert ld.cycle_bus_time_s == pytest.approx((55 + 8 * (135 + 125 + 135 + 105)) * 1e-6)
    assert ld.heartbeat_load == pytest.approx(8 * 65e-6 / 0.05)
    assert ld.load == pytest.approx(4.055 + 0.0104) and not ld.fits
    assert bus_load(1, 1000).fits and not bus_load(2, 1000).fits  # 2 axes need 1.055 ms per 1 ms cycle
    assert "8 axes x (2 RPDO + 2 TPDO) + SYNC at 1000 Hz" in ld.describe()


def test_budget_refuses_8_axes_at_1_khz_on_one_1_mbit_bus_and_says_what_fits():
    with pytest.raises(BusBudgetError) as err:
        check_bus_budget([8], 1000.0)
    msg = str(err.value)
    assert "8 axes x (2 RPDO + 2 TPDO) + SYNC at 1000 Hz need 33 frames" in msg
    assert "4.055 ms of bus time per cycle" in msg and "33,000 frames/s" in msg
    assert "406.5 % of a 1 Mbit/s bus" in msg and "limit 80 %" in msg
    assert "use 8 buses (1 axis each at 1000 Hz)" in msg
    assert "<= 194 Hz for 8 axes on one bus" in msg
    assert "CAN FD" in msg and "2 buses" in msg
    # several buses: only the overloaded one is named
    with pytest.raises(BusBudgetError, match=r"^bus 1: 2 axes"):
        check_bus_budget([1, 2], 1000.0)
    assert len(check_bus_budget([1] * 8, 1000.0)) == 8


def test_highest_rate_and_bus_plans():
    f = max_rate(8)
    assert f == pytest.approx((0.8 - 8 * 65e-6 / 0.05) / 4.055e-3)
    assert 194 < f < 195
    assert bus_load(8, 194).fits and not bus_load(8, 195).fits
    assert max_axes_per_bus(100.0) == 15
    assert plan_buses(8, 1000.0) == [[k] for k in range(8)]
    assert plan_buses(8, 300.0) == [[0, 1, 2, 3], [4, 5, 6, 7]]
    assert plan_buses(8, 100.0) == [list(range(8))]
    assert max_axes_per_bus(1000.0, layout=FD_LAYOUT) == 5
    with pytest.raises(BusBudgetError, match="no bus at 125 kbit/s carries even one axis"):
        plan_buses(8, 1000.0, bitrate=125_000)


def test_layouts_are_checked():
    with pytest.raises(DriveConfigError, match="TPDO1 has 10 bytes > 8"):
        PdoLayout("x", CLASSIC_LAYOUT.rpdos, ((PdoEntry(0x6041, 16, "sw"), PdoEntry(0x6064, 32, "p"),
                                               PdoEntry(0x606C, 32, "v")),))  # fmt: skip
    with pytest.raises(DriveConfigError, match="lack statusword"):
        PdoLayout("y", CLASSIC_LAYOUT.rpdos, CLASSIC_LAYOUT.tpdos[1:])
    assert FD_LAYOUT.frame_bytes(FD_LAYOUT.rpdos[0]) == 16  # 15 bytes -> DLC of 16
    assert CLASSIC_LAYOUT.frame_bytes(CLASSIC_LAYOUT.tpdos[1]) == 5
