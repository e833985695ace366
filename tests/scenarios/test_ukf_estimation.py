"""The ukf_estimation scenario reproduces thesis §3.4 (Figs. 3.18-3.20): the IMU bias within
5 s and a pose estimate at least as good as the forward kinematics of the encoders."""

from __future__ import annotations

import json
import math

from cdpr.config import load_robot
from scenarios.runner import get


def test_ukf_estimation_estimates_the_bias_within_5_s_and_beats_forward_kinematics(tmp_path):
    res = get("ukf_estimation").run(load_robot("thesis_sim"), 0, tmp_path)
    m = res.metrics
    assert res.passed
    assert 0.0 < m["bias_converged_s"] <= 5.0
    assert m["pose_rmse_ukf_m"] <= m["pose_rmse_fk_m"]
    assert m["orient_rmse_ukf_rad"] <= m["orient_rmse_fk_rad"]
    # poor sensors: 2 mm cable-length noise gives millimetres from the forward kinematics
    assert 5e-4 < m["pose_rmse_fk_m"] < 5e-3
    assert m["bias_error_final"] < 0.05
    assert m["tracking_error_max_m"] < 0.01  # the plant follows the trajectory
    for name in ("ukf_estimation_bias.png", "ukf_estimation_encoder.png", "ukf_estimation_pose.png"):
        assert (tmp_path / name).exists()
    out = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    for key in (
        "bias_converged_s",
        "pose_rmse_ukf_m",
        "pose_rmse_fk_m",
        "orient_rmse_ukf_rad",
        "orient_rmse_fk_rad",
    ):
        assert isinstance(out[key], float) and math.isfinite(out[key])
