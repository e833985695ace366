"""Campaigns (scenarios.campaign): plans, executors, results, resume, summary and the CLI.

The executor, resume and error tests run ``direct_torque`` with three periods per step
(about 0.4 s a run), the fastest scenario with its own parameters.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cdpr.config import load_robot
from scenarios.campaign import (
    CampaignError,
    CampaignSpec,
    LocalPool,
    Range,
    RayCluster,
    ResultsFile,
    execute_run,
    pareto_front,
    plan,
    run_campaign,
    summarise,
)
from scenarios.parameters import Parameter, ParameterError, bind
from server.cli import main

FAST = ("periods", ("3",))
# 2 torque amplitudes x 3 motor Coulomb frictions (a robot-file value) x 2 seeds = 12 runs
SMALL = CampaignSpec(
    "direct_torque",
    grid=(
        FAST,
        ("torque_fraction", ("0.04", "0.08")),
        ("robot.effects.friction.coulomb", ("0", "0.01", "0.02")),
    ),
    seeds=2,
)


def _identity(rows: list[dict]) -> list[dict]:
    """The rows without the wall time (the only column that may differ between executors)."""
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]


# --- plans and parameters ------------------------------------------------------------------
def test_plan_is_the_full_factorial_with_seeds_per_point():
    p = plan(SMALL)
    assert len(p.points) == 6 and len(p.runs) == 12
    assert [r.seed for r in p.runs[:4]] == [0, 1, 0, 1]  # common seeds across points
    assert [r.point for r in p.runs[:4]] == [0, 0, 1, 1]
    assert p.points[1] == {"periods": 3, "torque_fraction": 0.04, "robot.effects.friction.coulomb": 0.01}
    assert len({r.run_id for r in p.runs}) == 12
    assert [r.run_id for r in plan(SMALL).runs] == [r.run_id for r in p.runs]  # deterministic


def test_monte_carlo_draws_are_reproducible_and_inside_the_range():
    spec = CampaignSpec(
        "direct_torque", grid=(FAST,), random=(("torque_fraction", Range(0.01, 0.1, log=True)),), samples=5
    )
    a, b = plan(spec), plan(spec)
    vals = [q["torque_fraction"] for q in a.points]
    assert vals == [q["torque_fraction"] for q in b.points]
    assert all(0.01 <= v <= 0.1 for v in vals) and len(set(vals)) == 5
    other = plan(CampaignSpec("direct_torque", random=spec.random, samples=5, seed=1))
    assert [q["torque_fraction"] for q in other.points] != vals


def test_unknown_parameter_is_refused_naming_it_and_the_valid_ones():
    with pytest.raises(ParameterError) as e:
        plan(CampaignSpec("direct_torque", grid=(("torque_fractoin", ("0.1",)),)))
    msg = str(e.value)
    assert "'torque_fractoin'" in msg
    assert "torque_fraction" in msg and "periods" in msg and "robot.platform.mass" in msg
    assert "robot.effects.<effect>.<key>" in msg
    with pytest.raises(ParameterError, match="robot.platform.masss"):
        plan(CampaignSpec("direct_torque", grid=(("robot.platform.masss", ("1",)),)))
    with pytest.raises(ParameterError, match="robot.effects.friction.coulomb_"):
        plan(CampaignSpec("direct_torque", grid=(("robot.effects.friction.coulomb_", ("1",)),)))


def test_bad_values_name_the_parameter_and_the_reason():
    with pytest.raises(ParameterError, match=r"torque_fraction: must be <= 1"):
        plan(CampaignSpec("direct_torque", grid=(("torque_fraction", ("0.1", "2")),)))
    with pytest.raises(ParameterError, match=r"periods: expected an integer"):
        plan(CampaignSpec("direct_torque", grid=(("periods", ("3.5",)),)))
    with pytest.raises(ParameterError, match=r"(?s)robot.platform.mass = -1.0.*platform.mass: must be > 0"):
        plan(CampaignSpec("direct_torque", grid=(("robot.platform.mass", ("-1",)),)))
    with pytest.raises(ParameterError, match="'mu_scale' for scenario 'hold'.*declares no parameters"):
        plan(CampaignSpec("hold", grid=(("mu_scale", ("1",)),)))
    with pytest.raises(CampaignError, match="more than once"):
        CampaignSpec("direct_torque", grid=(("periods", ("3",)), ("periods", ("4",))))
    with pytest.raises(ParameterError, match="periods: must be >= 3"):
        bind({"periods": Parameter(6, "", minimum=3)}, {"periods": 2})


def test_robot_parameters_reach_the_robot_the_scenario_gets():
    p = plan(CampaignSpec("direct_torque", grid=(FAST, ("robot.motors.standstill_torque", ("2.0",)))))
    row = execute_run(p.runs[0], p.robot_data)
    assert row["status"] == "ok"
    assert row["metric.torque_amplitude_Nm"] == pytest.approx(0.05 * 2.0)  # 5 % of the new M0


def test_a_run_over_its_time_limit_is_a_timeout_row():
    p = plan(CampaignSpec("direct_torque", grid=(("periods", ("6",)),), timeout_s=0.05))
    row = execute_run(p.runs[0], p.robot_data)
    assert row["status"] == "timeout" and "timed out after 0.05 s" in row["error"]
    assert not any(k.startswith("metric.") for k in row)


# --- executors -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def local_rows(tmp_path_factory) -> list[dict]:
    out = tmp_path_factory.mktemp("local")
    outcome = run_campaign(plan(SMALL), out, LocalPool(2))
    assert outcome.executed == 12 and outcome.ok == 12 and outcome.failed == 0
    _, rows = ResultsFile.read(out / "results.parquet")
    return rows


def test_local_pool_writes_one_row_per_run(local_rows):
    assert [r["index"] for r in local_rows] == list(range(12))
    r = local_rows[3]
    assert r["status"] == "ok" and r["error"] == "" and r["passed"] is True
    assert r["param.torque_fraction"] == 0.04 and r["param.robot.effects.friction.coulomb"] == 0.01
    assert r["seed"] == 1 and r["wall_time_s"] > 0
    assert {"metric.velocity_amplitude_slope", "metric.max_rel_deviation_from_4_20"} <= set(r)
    # the friction changes the numbers; the seed of this deterministic scenario does not
    slopes = [r["metric.velocity_amplitude_slope"] for r in local_rows]
    assert slopes[0] == slopes[1] and slopes[0] != slopes[2]


def test_local_ray_instance_gives_the_same_rows_as_the_local_pool(local_rows, tmp_path):
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'cdpr[ray]')")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        outcome = run_campaign(plan(SMALL), tmp_path, RayCluster("auto"))
        assert ray.is_initialized()  # joined the running instance, left it running
    finally:
        ray.shutdown()
    assert outcome.executor == "ray" and outcome.ok == 12
    _, rows = ResultsFile.read(tmp_path / "results.parquet")
    assert _identity(rows) == _identity(local_rows)


def test_a_run_that_raises_is_a_row_with_its_error_and_the_rest_complete(tmp_path, capsys):
    code = main([
        "sweep", "direct_torque", "--param", "periods=3",
        "--param", "robot.effects.friction.coulomb=0.01,-1,0.02",
        "--workers", "1", "--out", str(tmp_path), "--json",
    ])  # fmt: skip
    assert code == 1  # some runs failed
    d = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert d["runs"] == 3 and d["ok"] == 2 and d["failed"] == 1
    _, rows = ResultsFile.read(tmp_path / "results.parquet")
    bad = rows[1]
    assert bad["status"] == "error" and bad["passed"] is None
    assert "ValueError" in bad["error"] and "friction.coulomb" in bad["error"] and ">= 0" in bad["error"]
    assert math.isnan(bad["wall_time_s"]) or bad["wall_time_s"] >= 0
    assert bad.get("metric.velocity_amplitude_slope") is None
    assert [r["status"] for r in (rows[0], rows[2])] == ["ok", "ok"]
    assert all(Path(f).exists() for f in d["figures"])


def test_cli_refuses_an_unknown_parameter_before_anything_runs(tmp_path, capsys):
    code = main(["sweep", "direct_torque", "--param", "bogus=1,2", "--out", str(tmp_path / "c")])
    assert code == 2
    err = capsys.readouterr().err
    assert "bogus" in err and "torque_fraction" in err and "robot.platform.mass" in err
    assert not (tmp_path / "c").exists()


# --- resume ------------------------------------------------------------------------------------
def test_a_killed_campaign_resumes_without_recomputing_finished_runs(tmp_path):
    values = "0.02,0.04,0.06,0.08"  # x 2 seeds = 8 runs
    # 12 periods: about 1 s a run on an idle machine, longer than the results file's 1 s
    # flush interval (with 3 periods all 8 runs could finish before a second flush)
    argv = ["sweep", "direct_torque", "--param", "periods=12", "--param", f"torque_fraction={values}"]
    argv += ["--seeds", "2", "--workers", "1", "--out", str(tmp_path)]
    results = tmp_path / "results.parquet"
    proc = subprocess.Popen(
        [sys.executable, "-m", "server.cli", *argv], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True,
    )  # fmt: skip
    before: list[dict] = []
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if results.exists():
                _, before = ResultsFile.read(results)
                if len(before) >= 2:
                    break
            time.sleep(0.1)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the campaign and its pool
        proc.wait()
    _, before = ResultsFile.read(results)
    assert 2 <= len(before) < 8, "the campaign should be killed half-way"
    spec = CampaignSpec(
        "direct_torque", grid=(("periods", ("12",)), ("torque_fraction", tuple(values.split(",")))), seeds=2
    )
    with pytest.raises(CampaignError, match="--resume"):
        run_campaign(plan(spec), tmp_path, LocalPool(1), summary=False)
    other = CampaignSpec("direct_torque", grid=spec.grid, seeds=3)
    with pytest.raises(CampaignError, match="different campaign"):
        run_campaign(plan(other), tmp_path, LocalPool(1), resume=True, summary=False)
    outcome = run_campaign(plan(spec), tmp_path, LocalPool(1), resume=True)
    assert outcome.skipped == len(before) and outcome.executed == 8 - len(before)
    _, after = ResultsFile.read(results)
    assert [r["index"] for r in after] == list(range(8)) and all(r["status"] == "ok" for r in after)
    by_id = {r["run_id"]: r for r in after}
    for r in before:  # untouched, wall time included: not recomputed
        assert by_id[r["run_id"]] == r


# --- summary -------------------------------------------------------------------------------------
def test_pareto_front_minimises_both():
    x = [1.0, 2.0, 3.0, 2.5, math.nan, 0.5]
    y = [5.0, 2.0, 1.0, 3.0, 0.0, 9.0]
    assert pareto_front(x, y) == [5, 0, 1, 2]


def test_controller_sweep_summary_draws_the_pareto_front_with_the_thesis_point(tmp_path):
    """The summary of an ASTSMC mu sweep, on synthetic rows (the real sweep takes minutes)."""
    spec = CampaignSpec("astsmc_vs_tsmc", grid=(("mu_scale", ("0.5", "1", "2", "4")),), seeds=2)
    p = plan(spec, load_robot("thesis_sim"))
    rows = []
    for r in p.runs:
        mu = float(r.params["mu_scale"])
        rows.append({
            "index": r.index, "run_id": r.run_id, "seed": r.seed, "status": "ok", "param.mu_scale": mu,
            "metric.astsmc.max_pos_error_m": 1e-3 * mu + 1e-5 * r.seed, "metric.astsmc.chattering": 10 / mu,
            "metric.tsmc.max_pos_error_m": 0.02, "metric.tsmc.chattering": 30.0,
        })  # fmt: skip
    rows[-1] = {**rows[-1], "status": "error", "metric.astsmc.max_pos_error_m": None}
    s = summarise(p, rows, tmp_path)
    assert s.front == [0, 1, 2, 3]  # error up, chattering down: every point is a trade-off
    assert s.reference == 1 and s.points[1]["mu_scale"] == 1.0
    assert s.points[3]["ok"] == 1 and s.points[3]["runs"] == 2
    assert s.points[0]["mean.astsmc.max_pos_error_m"] == pytest.approx(5e-4 + 5e-6)
    assert (tmp_path / "pareto.png").exists() and (tmp_path / "metrics_vs_mu_scale.png").exists()
    assert (tmp_path / "summary.csv").read_text().startswith("point,mu_scale,runs,ok,")


def test_astsmc_parameters_default_to_the_scenario_settings():
    from scenarios.astsmc_vs_tsmc import GAINS, PARAMETERS, stack_gains

    p = bind(PARAMETERS, None)
    assert stack_gains(p) is GAINS
    g = stack_gains({**p, "mu_scale": 2.0})
    assert g.astsmc.mu_scale == 2.0 and np.array_equal(g.astsmc.omega, GAINS.astsmc.omega)
    assert g.differentiator_L == GAINS.differentiator_L
