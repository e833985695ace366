"""The supervisor's capacity-margin check, inline and deferred to the loop's slack."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr.config import RobotConfig, load_robot
from cdpr.signals import AxisMode, Command
from cdpr.workspace import pose_margins
from server.supervisor import Supervisor, SupervisorLimits, Violation

INSIDE = np.array([0.0, 0.0, 0.85, 0.0, 0.0, 0.0])  # the MiCaRoSi's centre: margin ~20 N
OUTSIDE = np.array([0.0, 0.0, 0.85, 0.0, 0.0, 0.4])  # inside the box, yawed out of the WFW


@pytest.fixture(scope="module")
def robot() -> RobotConfig:
    r = load_robot("micarosi")
    assert pose_margins([INSIDE], r)[0] > 10.0 and pose_margins([OUTSIDE], r)[0] < -5.0
    return r


def _check(sup: Supervisor, pose: np.ndarray) -> Violation | None:
    m = sup.robot.m
    return sup.check(
        Command.uniform(AxisMode.TORQUE, np.zeros(m)), np.full(m, 50.0), "ok", pose, np.zeros(6), pose,
        True, False, False,
    )  # fmt: skip


def _first_violation(sup: Supervisor, pose: np.ndarray, cycles: int) -> tuple[int, Violation] | None:
    for k in range(1, cycles + 1):
        v = _check(sup, pose)
        if v is not None:
            return k, v
    return None


def test_inline_margin_holds_outside_the_wrench_feasible_workspace_at_its_period(robot: RobotConfig) -> None:
    sup = Supervisor(robot, SupervisorLimits(margin_every=10))
    assert _first_violation(sup, INSIDE, 40) is None
    assert sup.last_margin == pytest.approx(pose_margins([INSIDE], robot)[0], rel=1e-9)
    sup = Supervisor(robot, SupervisorLimits(margin_every=10))
    hit = _first_violation(sup, OUTSIDE, 40)
    assert hit is not None
    k, v = hit
    assert k == 10 and v.check == "workspace" and v.action.value == "hold"
    assert "capacity margin" in v.reason and sup.last_margin < 0


def test_deferred_margin_is_computed_by_the_caller_and_acted_on_by_the_next_check(robot: RobotConfig) -> None:
    sup = Supervisor(robot, SupervisorLimits(margin_every=10))
    sup.defer_margin = True
    assert not sup.margin_due()  # no pose checked yet
    with pytest.raises(RuntimeError, match="needs a pose"):
        sup.update_margin()
    for _ in range(10):
        assert _check(sup, OUTSIDE) is None  # the check itself does not compute it
    assert sup.margin_due()
    margin = sup.update_margin()  # as the loop does after the write
    assert margin == pytest.approx(pose_margins([OUTSIDE], robot)[0], rel=1e-9)
    assert not sup.margin_due()
    v = _check(sup, OUTSIDE)
    assert v is not None and v.check == "workspace" and f"{margin:.2f} N" in v.reason
    assert _check(sup, OUTSIDE) is None  # one margin, one violation; the next is due in 10 cycles


def test_deferred_margin_falls_back_inline_when_the_caller_never_finds_time(robot: RobotConfig) -> None:
    sup = Supervisor(robot, SupervisorLimits(margin_every=10))
    sup.defer_margin = True
    hit = _first_violation(sup, OUTSIDE, 100)
    assert hit is not None and hit[0] == 30 and hit[1].check == "workspace"
