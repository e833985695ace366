"""The discrepancy workflow on simulated recordings with hidden effects (CI-sized subset).

Every effect of the library is hidden once in a short recording of the simulated
MiCaRoSi (the plant has it, the recording's robot file does not), alternating the two
noise levels; one recording has no hidden effect and one has two.  The full grid (all
effects x several seeds x both noise levels) is ``benchmarks/diagnose.py``.
Recordings are generated once per session (deterministic seeds).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calibration.diagnose import NO_DISCREPANCY, Diagnosis, diagnose, main
from calibration.diagnose_demo import demo_robot, hidden_truth, make_recording, param_error
from calibration.effects import EFFECT_NAMES
from cdpr.recording import Recording, RecordingError

DURATION = 10.0  # s
PERIOD = 0.004  # s (250 Hz)
PAIR = ("coulomb_friction", "payload_mass")


@pytest.fixture(scope="session")
def robot() -> Any:
    return demo_robot(PERIOD)


@pytest.fixture(scope="session")
def results(robot: Any) -> dict[str, tuple[dict[str, Any], Recording, Diagnosis]]:
    """name -> (truth, recording, diagnosis); one recording per effect, plus none and a pair."""
    out: dict[str, tuple[dict[str, Any], Recording, Diagnosis]] = {}
    cases: list[tuple[str, tuple[str, ...]]] = [(n, (n,)) for n in EFFECT_NAMES]
    cases += [("none", ()), ("pair", PAIR)]
    for k, (label, names) in enumerate(cases):
        effects: dict[str, Any] = {}
        truth: dict[str, Any] = {}
        for n in names:
            eff, tr = hidden_truth(n, robot, seed=k)
            for key, val in eff.items():
                effects.setdefault(key, {}).update(val)
            truth[n] = tr
        rec = make_recording(
            effects, duration=DURATION, control_period=PERIOD, noise=("low", "high")[k % 2], seed=k
        )
        out[label] = (truth, rec, diagnose(rec, workers=1, n_bootstrap=20))
    return out


@pytest.mark.parametrize("name", EFFECT_NAMES)
def test_hidden_effect_is_named_and_fitted(results: dict[str, Any], name: str) -> None:
    truth, _rec, dg = results[name]
    ranked = [r["name"] for r in dg.ranking]
    assert ranked.index(name) <= 1, f"{name} ranked {ranked.index(name) + 1}: {ranked[:3]}"
    named = [e["name"] for e in dg.effects]
    assert named and named[0] == name, f"named {named} for hidden {name}"
    assert dg.verdict != NO_DISCREPANCY
    fitted = dg.effects[0]["params"]
    if name != "anchor_error":  # 24 parameters, the ones across the cables weakly excited
        assert param_error(truth[name], fitted) <= 0.25, (truth[name], fitted)


def test_ranked_first_rate_and_parameter_accuracy(results: dict[str, Any]) -> None:
    first = [results[n][2].ranking[0]["name"] == n for n in EFFECT_NAMES]
    assert np.mean(first) >= 0.9
    errors = [param_error(results[n][0][n], results[n][2].effects[0]["params"]) for n in EFFECT_NAMES]
    assert float(np.median(errors)) <= 0.10, dict(zip(EFFECT_NAMES, np.round(errors, 3), strict=True))


def test_held_out_gap_shrinks(results: dict[str, Any]) -> None:
    shrink_all, shrink_aff = [], []
    for n in EFFECT_NAMES:
        _truth, _rec, dg = results[n]
        shrink_all.append(1 - dg.gap_after["overall"] / dg.gap_before["overall"])
        aff = _affected_shrink(dg)
        shrink_aff.append(aff)
        assert aff >= 0.5, f"{n}: the affected channel shrinks only {aff:.0%}"
    assert float(np.median(shrink_all)) >= 0.6, np.round(shrink_all, 2)
    assert float(np.median(shrink_aff)) >= 0.8, np.round(shrink_aff, 2)


def _affected_shrink(dg: Diagnosis) -> float:
    """Shrink of the held-out RMS of the worst channel before the fit."""
    chans = [k for k in dg.gap_before if k != "overall"]
    worst = max(chans, key=lambda k: dg.gap_before[k] / max(_floor_of(dg, k), 1e-300))
    return 1.0 - dg.gap_after[worst] / dg.gap_before[worst]


def _floor_of(dg: Diagnosis, channel: str) -> float:
    for g in dg.before.groups:
        names = dg.before.channel_names(g)
        if channel in names:
            return float(dg.before.floor[g][names.index(channel)])
    return math.nan


def test_no_hidden_effect_gives_no_significant_discrepancy(results: dict[str, Any]) -> None:
    _truth, _rec, dg = results["none"]
    assert dg.verdict == NO_DISCREPANCY
    assert dg.effects == []


def test_two_hidden_effects_are_both_named(results: dict[str, Any]) -> None:
    _truth, _rec, dg = results["pair"]
    named = {e["name"] for e in dg.effects}
    assert set(PAIR) <= named, named


def test_cli_json_report_and_robot_file(results: dict[str, Any], tmp_path: Path, capsys: Any) -> None:
    """The command line on a written recording, fitting on the process pool (2 workers)."""
    _truth, rec, _dg = results["payload_mass"]
    from cdpr.recording import RecordingWriter

    robot = rec.meta["robot"]
    w = RecordingWriter(tmp_path / "run", rec.m, robot=robot, sample_rate_hz=1 / PERIOD,
                        channels=rec.meta["channels"], flush_seconds=100.0)  # fmt: skip
    block = np.column_stack([rec.data[c] for c in w.columns])
    for row in block:
        w.append(row)
    w.close()
    out = tmp_path / "report"
    assert main([str(w.path), "--json", "--out", str(out), "--workers", "2"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert set(obj) >= {"effects", "gap_before", "gap_after", "verdict"}
    assert obj["effects"][0]["name"] == "payload_mass"
    assert set(obj["effects"][0]) >= {"name", "params", "ci95"}
    assert obj["gap_after"]["overall"] < obj["gap_before"]["overall"]
    for f in ("report.md", "report.html", "robot.yaml", "residuals.png", "where.png", "ranking.png"):
        assert (out / f).exists(), f
    from cdpr.config import load_robot

    fitted = load_robot(out / "robot.yaml")
    assert "platform_error" in fitted.effects
    assert fitted.effects["platform_error"]["payload_mass"] == pytest.approx(
        obj["effects"][0]["params"]["payload_mass"]
    )


def test_bad_input_is_named(results: dict[str, Any], capsys: Any) -> None:
    _truth, rec, _dg = results["none"]
    data = dict(rec.data)
    data.pop("torque_3")
    with pytest.raises(RecordingError, match="torque_3"):
        diagnose(Recording(data, rec.meta), workers=1)
    data = {k: np.array(v, dtype=float) for k, v in rec.data.items()}
    data["length_2"][500] = np.nan
    with pytest.raises(RecordingError, match=r"length_2.*row 500"):
        diagnose(Recording(data, rec.meta), workers=1)
    assert main(["--demo", "friction_of_doom"]) == 2
    assert "friction_of_doom" in capsys.readouterr().err


def test_csv_recording_with_robot_option(results: dict[str, Any], tmp_path: Path, capsys: Any) -> None:
    """A CSV export (no metadata) with the model named by --robot, through ``add_parser``."""
    import argparse

    from calibration.diagnose import add_parser

    _truth, rec, _dg = results["imu_bias"]
    cols = [c for c in rec.data if not c.startswith(("mocap_", "ref_", "tension_cmd_"))]
    path = tmp_path / "scope.csv"
    block = np.column_stack([rec.data[c] for c in cols])
    path.write_text(
        "# exported\n" + ",".join(cols) + "\n" + "\n".join(",".join(f"{v:.9g}" for v in r) for r in block)
    )
    parser = argparse.ArgumentParser(prog="cdpr")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["diagnose", str(path), "--robot", "micarosi", "--json", "--workers", "1"])
    assert args.func(args, None) == 0
    obj = json.loads(capsys.readouterr().out)
    assert [e["name"] for e in obj["effects"]][:1] == ["imu_bias"]
