"""The friction scenarios reproduce thesis §3.2.1 (Figs. 3.2-3.7), §4.2.5 and (4.17)-(4.20)."""

from __future__ import annotations

from cdpr.config import load_robot
from scenarios.runner import get


def test_friction_compensation_meets_the_thesis_ratios(tmp_path):
    res = get("friction_compensation").run(load_robot("thesis_sim"), 0, tmp_path)
    m = res.metrics
    assert res.passed
    assert m["mae_ratio_fast"] <= 0.15 and m["mae_ratio_slow"] <= 0.20
    assert m["mae_ratio_ramp"] < 1.0
    assert abs(m["kc_final_Nm"] - 2.0) < 0.5  # the last level of (3.12)
    assert (tmp_path / "friction_compensation.png").exists()


def test_friction_bench_compensation_lowers_the_error(tmp_path):
    res = get("friction_bench").run(load_robot("micarosi"), 0, tmp_path)
    m = res.metrics
    assert res.passed
    assert m["rel_error_on"] < 0.5 * m["rel_error_off"]
    assert m["force_range_N"] > 50.0  # the 1 mm stroke loads the elastic cable
    assert (tmp_path / "friction_bench.png").exists()


def test_direct_torque_speed_amplitude_falls_as_one_over_frequency(tmp_path):
    res = get("direct_torque").run(load_robot("micarosi"), 0, tmp_path)
    assert res.passed
    assert abs(res.metrics["velocity_amplitude_slope"] + 1.0) <= 0.1
    assert res.metrics["max_rel_deviation_from_4_20"] < 0.05
    assert (tmp_path / "direct_torque.png").exists()
