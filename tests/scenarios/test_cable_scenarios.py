"""The cable scenarios reproduce thesis §4.1 (Table 4.1, the decay experiment), §3.5.2 and §3.5.3."""

from __future__ import annotations

import json

from cdpr.config import load_robot
from scenarios.runner import get

CRS = load_robot("crs_cable")


def test_cable_resonance_table_4_1(tmp_path):
    res = get("cable_resonance").run(CRS, 0, tmp_path)
    d = json.loads(json.dumps(res.to_dict()))
    assert res.passed
    for key in ("fem_hz", "dsm_hz", "measured_hz"):
        assert set(d[key]) == {"C1", "C2", "C3"} and all(len(v) == 4 for v in d[key].values())
    for model in ("fem_hz", "dsm_hz"):
        for c in ("C2", "C3"):
            assert abs(d[model][c][0] / d["measured_hz"][c][0] - 1) <= 0.10
        for k in range(4):
            assert d[model]["C1"][k] < d[model]["C2"][k] < d[model]["C3"][k]
    assert d["measured_hz"]["C3"] == [6.55, 13.02, 19.6, 24.72]
    assert all(d["dsm_valid"].values())
    assert (tmp_path / "cable_resonance.png").exists()


def test_cable_decay_recovers_the_damping_ratios(tmp_path):
    res = get("cable_decay").run(CRS, 0, tmp_path)
    m = res.metrics
    assert res.passed
    assert m["zeta_true"] == {"x": 0.0095, "y": 0.0044, "z": 0.0028}
    for ax in "xyz":
        assert abs(m["zeta_estimated"][ax] / m["zeta_true"][ax] - 1) <= 0.10
    assert (tmp_path / "cable_decay.png").exists()


def test_cable_damping_injection(tmp_path):
    res = get("cable_damping").run(CRS, 0, tmp_path)
    r = res.metrics["ke_reduction"]
    assert res.passed
    assert r["C1"] >= 0.90 and r["C2"] >= 0.60 and r["C3"] >= r["C1"]
    assert res.metrics["max_controlled_energy_increase_J"] <= 1e-9
    assert (tmp_path / "cable_damping.png").exists()


def test_cable_winding_energy_balance(tmp_path):
    res = get("cable_winding").run(CRS, 0, tmp_path)
    m = res.metrics
    assert res.passed
    assert m["energy_balance_rel_error"] <= 1e-3
    assert m["elements_wound_max"] > m["elements_wound_start"]
    assert m["activation_matches_3_115"]
    assert (tmp_path / "cable_winding.png").exists()
