"""Tests for the ``cdpr`` command line (server/cli.py): the real command and main() in-process."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from cdpr.config import load_robot, preset_names
from cdpr.kinematics import cable_lengths, jacobian
from server import cli

MAIN = Path(__file__).resolve().parents[2]
POSE_DEG = "0.05,-0.02,0.9,5,0,-3"
POSE_RAD = np.array([0.05, -0.02, 0.9, math.radians(5), 0.0, math.radians(-3)])
FK_POSE = np.array([0.05, -0.02, 0.9, 0.1, 0.05, -0.08])
THESIS_LIMITS = [0.001287, 0.001346, 0.001404, 0.001463]


def _command() -> list[str]:
    """The installed ``cdpr`` console script, else ``python -m server.cli``."""
    beside = Path(sys.executable).with_name("cdpr")
    if beside.is_file() and os.access(beside, os.X_OK):
        return [str(beside)]
    found = shutil.which("cdpr")
    if found:
        return [found]
    return [sys.executable, "-m", "server.cli"]


def run(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, COLUMNS="250", NO_COLOR="1")
    return subprocess.run([*_command(), *args], cwd=MAIN, env=env, capture_output=True, text=True, timeout=60)


def one_json_line(stdout: str) -> dict:
    """The stdout of a --json command: exactly one line holding one JSON object."""
    lines = stdout.splitlines()
    assert len(lines) == 1, stdout
    assert stdout.endswith("\n")
    obj = json.loads(lines[0])
    assert isinstance(obj, dict)
    return obj


@pytest.fixture
def call(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch):  # noqa: ANN201
    """Run ``cli.main(argv)`` in-process; returns (exit code, stdout, stderr)."""
    monkeypatch.setenv("COLUMNS", "250")
    monkeypatch.setenv("NO_COLOR", "1")

    def _call(*argv: str) -> tuple[int, str, str]:
        capsys.readouterr()
        code = cli.main(list(argv))
        out, err = capsys.readouterr()
        return code, out, err

    return _call


def _csv(values) -> str:  # noqa: ANN001
    return ",".join(repr(float(v)) for v in values)


# --- info ----------------------------------------------------------------------------------
def test_info_json_subprocess() -> None:
    r = run("info", "--json")
    assert r.returncode == 0, r.stderr
    s = one_json_line(r.stdout)
    assert s["name"] == "micarosi"
    assert s["cables"] == 8
    assert s["platform_mass_kg"] == 2.6
    assert s["platform_inertia_kgm2"] == [[0.04613, 0, 0], [0, 0.04613, 0], [0, 0, 0.04873]]
    assert s == load_robot("micarosi").summary()


@pytest.mark.parametrize("name", ["crs_cable", "micarosi_cad", "thesis_sim"])
def test_info_json_of_each_preset(call, name: str) -> None:  # noqa: ANN001
    code, out, _ = call("info", "--robot", name, "--json")
    assert code == 0
    s = one_json_line(out)
    robot = load_robot(name)
    assert s["name"] == name
    assert s["cables"] == robot.m
    assert s["platform_mass_kg"] == robot.platform.mass


def test_info_list(call) -> None:  # noqa: ANN001
    code, out, _ = call("info", "--list", "--json")
    assert code == 0
    assert one_json_line(out) == {"presets": ["crs_cable", "micarosi", "micarosi_cad", "thesis_sim"]}
    assert preset_names() == ["crs_cable", "micarosi", "micarosi_cad", "thesis_sim"]
    code, out, _ = call("info", "--list")
    assert code == 0
    assert out.split() == ["crs_cable", "micarosi", "micarosi_cad", "thesis_sim"]


def test_info_human_output(call) -> None:  # noqa: ANN001
    code, out, err = call("info", "--robot", "thesis_sim")
    assert code == 0
    assert err == ""
    assert "thesis_sim" in out
    assert "platform_mass_kg" in out
    # the anchor table lists a_1 = (5, 5, 10) of Table 3.2
    assert "5.0000" in out and "10.0000" in out
    code, out, _ = call("info")
    assert code == 0
    assert "micarosi" in out
    assert "-0.9070" in out  # a_1 x of Table 4.2


def test_info_nonexistent_robot_subprocess() -> None:
    r = run("info", "--robot", "/nonexistent.yaml")
    assert r.returncode == 2
    assert r.stdout == ""
    err = " ".join(r.stderr.split())
    assert "error" in err
    assert "no robot preset or file named '/nonexistent.yaml'" in err
    assert "presets: crs_cable, micarosi, micarosi_cad, thesis_sim" in err
    assert "Traceback" not in r.stderr


def test_info_invalid_robot_file(call, tmp_path: Path) -> None:  # noqa: ANN001
    data = load_robot("micarosi").model_dump()
    data["platform"]["mass"] = -2.6
    data["tension"]["max"] = 1.0
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    code, out, err = call("info", "--robot", str(bad), "--json")
    assert code == 2
    assert out == ""
    assert "platform.mass: must be > 0" in err
    assert "tension: max must be > min" in err
    # and through the real command
    r = run("info", "--robot", str(bad))
    assert r.returncode == 2
    assert "platform.mass: must be > 0" in r.stderr
    assert "Traceback" not in r.stderr


def test_info_of_a_valid_robot_file(call, tmp_path: Path) -> None:  # noqa: ANN001
    data = load_robot("thesis_sim").model_dump()
    data["name"] = "my_robot"
    p = tmp_path / "mine.yaml"
    p.write_text(yaml.safe_dump(data))
    code, out, _ = call("info", "--robot", str(p), "--json")
    assert code == 0
    s = one_json_line(out)
    assert s["name"] == "my_robot"
    assert s["platform_mass_kg"] == 40.0


# --- kinematics ik -------------------------------------------------------------------------
def test_ik_json_subprocess_degrees() -> None:
    r = run("kinematics", "ik", "--robot", "micarosi", "--pose", POSE_DEG, "--deg", "--json")
    assert r.returncode == 0, r.stderr
    out = one_json_line(r.stdout)
    robot = load_robot("micarosi")
    assert out["robot"] == "micarosi"
    np.testing.assert_allclose(out["pose"], POSE_RAD, rtol=0, atol=1e-15)
    ls, le = np.array(out["lengths_simplified"]), np.array(out["lengths_extended"])
    assert ls.shape == le.shape == (8,)
    np.testing.assert_allclose(ls, cable_lengths(POSE_RAD, robot, "simplified"), rtol=1e-14)
    np.testing.assert_allclose(le, cable_lengths(POSE_RAD, robot, "extended"), rtol=1e-14)
    # 10 mm pulleys: the wrapped length is longer than the straight line, by under 2 mm
    assert np.all(le > ls)
    assert np.all(le - ls < 2e-3)
    J = np.array(out["structure_matrix"])
    assert J.shape == (8, 6)
    assert out["structure_matrix_model"] == "simplified"
    np.testing.assert_allclose(J, jacobian(POSE_RAD, robot, "simplified"), rtol=1e-13, atol=1e-15)
    # rows start with -n_i^T: unit vectors
    np.testing.assert_allclose(np.linalg.norm(J[:, :3], axis=1), 1.0, atol=1e-12)


def test_ik_lengths_are_the_distances_anchor_to_platform_point(call) -> None:  # noqa: ANN001
    code, out, _ = call("kinematics", "ik", "--pose", "0,0,0.8,0,0,0", "--json")
    assert code == 0
    robot = load_robot("micarosi")
    expected = np.linalg.norm(robot.a - (np.array([0.0, 0.0, 0.8]) + robot.b), axis=1)
    np.testing.assert_allclose(one_json_line(out)["lengths_simplified"], expected, rtol=1e-15)


def test_ik_extended_model_jacobian(call) -> None:  # noqa: ANN001
    code, out, _ = call("kinematics", "ik", "--pose", POSE_DEG, "--deg", "--model", "extended", "--json")
    assert code == 0
    o = one_json_line(out)
    assert o["structure_matrix_model"] == "extended"
    np.testing.assert_allclose(
        o["structure_matrix"], jacobian(POSE_RAD, load_robot("micarosi"), "extended"), rtol=1e-13, atol=1e-15
    )


def test_ik_without_deg_takes_radians(call) -> None:  # noqa: ANN001
    code, out, _ = call("kinematics", "ik", "--pose", _csv(POSE_RAD), "--json")
    assert code == 0
    o = one_json_line(out)
    np.testing.assert_allclose(
        o["lengths_simplified"], cable_lengths(POSE_RAD, load_robot("micarosi")), rtol=1e-14
    )


@pytest.mark.parametrize("form", ["separate", "equals"])
def test_ik_negative_numbers_in_pose(call, form: str) -> None:  # noqa: ANN001
    argv = ["--pose", "-0.1,0,0.8,0,0,0"] if form == "separate" else ["--pose=-0.1,0,0.8,0,0,0"]
    code, out, err = call("kinematics", "ik", *argv, "--json")
    assert code == 0, err
    o = one_json_line(out)
    assert o["pose"] == [-0.1, 0.0, 0.8, 0.0, 0.0, 0.0]
    np.testing.assert_allclose(
        o["lengths_simplified"],
        cable_lengths([-0.1, 0.0, 0.8, 0.0, 0.0, 0.0], load_robot("micarosi")),
        rtol=1e-14,
    )


def test_ik_negative_pose_subprocess() -> None:
    r = run("kinematics", "ik", "--pose", "-0.1,0,0.8,0,0,-2", "--deg", "--json")
    assert r.returncode == 0, r.stderr
    assert one_json_line(r.stdout)["pose"][0] == -0.1


def test_ik_human_output(call) -> None:  # noqa: ANN001
    code, out, _ = call("kinematics", "ik", "--pose", POSE_DEG, "--deg")
    assert code == 0
    assert "micarosi" in out
    ls = cable_lengths(POSE_RAD, load_robot("micarosi"))
    assert f"{ls[0]:.6f}" in out
    assert f"{ls[7]:.6f}" in out


@pytest.mark.parametrize("pose", ["1,2,3", "0,0,0.8,0,0,0,0", ""])
def test_ik_wrong_count_of_pose_values(call, pose: str) -> None:  # noqa: ANN001
    code, out, err = call("kinematics", "ik", "--pose", pose, "--json")
    assert code == 2
    assert out == ""
    assert "--pose" in err
    assert "expected 6 values" in err


@pytest.mark.parametrize("pose", ["0,0,0.8,a,0,0", "x", "0;0;0.8;0;0;0"])
def test_ik_non_numeric_pose(call, pose: str) -> None:  # noqa: ANN001
    code, out, err = call("kinematics", "ik", "--pose", pose)
    assert code == 2
    assert out == ""
    assert "--pose" in err
    assert "expected comma-separated numbers" in err


@pytest.mark.parametrize("pose", ["0,0,nan,0,0,0", "inf,0,0.8,0,0,0"])
def test_ik_non_finite_pose(call, pose: str) -> None:  # noqa: ANN001
    code, out, err = call("kinematics", "ik", "--pose", pose, "--json")
    assert code == 2
    assert out == ""
    assert "--pose" in err
    assert "finite" in err


def test_ik_wrong_pose_count_subprocess() -> None:
    r = run("kinematics", "ik", "--pose", "1,2,3", "--json")
    assert r.returncode == 2
    assert r.stdout == ""
    assert "--pose" in r.stderr
    assert "Traceback" not in r.stderr


def test_ik_missing_pose_is_a_usage_error(call) -> None:  # noqa: ANN001
    with pytest.raises(SystemExit) as ei:
        call("kinematics", "ik", "--json")
    assert ei.value.code == 2


def test_error_message_with_brackets_is_printed_verbatim(call) -> None:  # noqa: ANN001
    code, _, err = call("kinematics", "ik", "--pose", "[/x]")
    assert code == 2
    assert "[/x]" in err


def test_robot_path_with_brackets_is_named_verbatim(call) -> None:  # noqa: ANN001
    code, _, err = call("info", "--robot", "[red]missing.yaml")
    assert code == 2
    assert "[red]missing.yaml" in err


# --- kinematics fk -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fk_lengths() -> np.ndarray:
    return cable_lengths(FK_POSE, load_robot("micarosi"))


def test_fk_of_ik_lengths_recovers_the_pose_subprocess(fk_lengths: np.ndarray) -> None:
    r = run("kinematics", "fk", "--robot", "micarosi", "--lengths", _csv(fk_lengths), "--json")
    assert r.returncode == 0, r.stderr
    o = one_json_line(r.stdout)
    assert o["converged"] is True
    assert o["robot"] == "micarosi"
    assert o["model"] == "simplified"
    np.testing.assert_allclose(o["pose"], FK_POSE, rtol=0, atol=1e-9)
    assert isinstance(o["iterations"], int) and 1 <= o["iterations"] <= 50
    assert 0.0 <= o["residual"] < 1e-9
    assert 0.0 <= o["max_residual"] < 1e-9
    assert o["residual"] <= o["max_residual"] + 1e-18
    assert isinstance(o["reason"], str) and o["reason"]


def test_fk_round_trip_through_ik_command(call) -> None:  # noqa: ANN001
    code, out, _ = call("kinematics", "ik", "--pose", POSE_DEG, "--deg", "--json")
    assert code == 0
    lengths = one_json_line(out)["lengths_simplified"]
    code, out, _ = call("kinematics", "fk", "--lengths", _csv(lengths), "--json")
    assert code == 0
    o = one_json_line(out)
    assert o["converged"] is True
    np.testing.assert_allclose(o["pose"], POSE_RAD, rtol=0, atol=1e-9)


def test_fk_extended_model(call) -> None:  # noqa: ANN001
    robot = load_robot("micarosi")
    le = cable_lengths(FK_POSE, robot, "extended")
    code, out, _ = call("kinematics", "fk", "--lengths", _csv(le), "--model", "extended", "--json")
    assert code == 0
    o = one_json_line(out)
    assert o["converged"] is True
    assert o["model"] == "extended"
    np.testing.assert_allclose(o["pose"], FK_POSE, rtol=0, atol=1e-8)


def test_fk_human_output_converged(call, fk_lengths: np.ndarray) -> None:  # noqa: ANN001
    code, out, _ = call("kinematics", "fk", "--lengths", _csv(fk_lengths))
    assert code == 0
    assert "converged" in out
    assert "did not converge" not in out
    assert "0.050000, -0.020000, 0.900000" in out
    deg = np.degrees(FK_POSE[3:])
    assert f"{deg[0]:.4f}" in out


def test_fk_inconsistent_lengths(call, fk_lengths: np.ndarray) -> None:  # noqa: ANN001
    bad = fk_lengths.copy()
    bad[0] += 0.05
    code, out, _ = call("kinematics", "fk", "--lengths", _csv(bad), "--json")
    assert code == 1
    o = one_json_line(out)
    assert o["converged"] is False
    assert o["residual"] > 1e-4  # the tolerance of --tol
    code, out, _ = call("kinematics", "fk", "--lengths", _csv(bad))
    assert code == 1
    assert "did not converge" in " ".join(out.split())


def test_fk_inconsistent_lengths_subprocess(fk_lengths: np.ndarray) -> None:
    bad = fk_lengths.copy()
    bad[3] += 0.05
    r = run("kinematics", "fk", "--lengths", _csv(bad), "--json")
    assert r.returncode == 1
    assert one_json_line(r.stdout)["converged"] is False


def test_fk_loose_tolerance_accepts_a_small_inconsistency(call, fk_lengths: np.ndarray) -> None:  # noqa: ANN001
    noisy = fk_lengths + 1e-6 * np.array([1, -1, 1, -1, 1, -1, 1, -1])
    code, out, _ = call("kinematics", "fk", "--lengths", _csv(noisy), "--json")
    assert code == 0
    o = one_json_line(out)
    assert o["converged"] is True
    np.testing.assert_allclose(o["pose"][:3], FK_POSE[:3], atol=1e-4)
    code, out, _ = call("kinematics", "fk", "--lengths", _csv(noisy), "--tol", "1e-9", "--json")
    assert code == 1
    assert one_json_line(out)["converged"] is False


@pytest.mark.parametrize("n", [3, 7, 9])
def test_fk_wrong_number_of_lengths(call, fk_lengths: np.ndarray, n: int) -> None:  # noqa: ANN001
    vals = np.resize(fk_lengths, n)
    code, out, err = call("kinematics", "fk", "--lengths", _csv(vals), "--json")
    assert code == 2
    assert out == ""
    assert "--lengths" in err
    assert f"expected 8 values, got {n}" in err


@pytest.mark.parametrize("index,value", [(0, 0.0), (4, -1.2), (7, -0.0)])
def test_fk_non_positive_length(call, fk_lengths: np.ndarray, index: int, value: float) -> None:  # noqa: ANN001
    vals = fk_lengths.copy()
    vals[index] = value
    code, out, err = call("kinematics", "fk", "--lengths", _csv(vals), "--json")
    assert code == 2
    assert out == ""
    assert "--lengths" in err
    assert "must be > 0" in err


def test_fk_negative_first_length_subprocess(fk_lengths: np.ndarray) -> None:
    vals = fk_lengths.copy()
    vals[0] = -1.0
    r = run("kinematics", "fk", "--lengths", _csv(vals), "--json")
    assert r.returncode == 2
    assert "--lengths" in r.stderr
    assert "Traceback" not in r.stderr


def test_fk_with_x0(call, fk_lengths: np.ndarray) -> None:  # noqa: ANN001
    code, out, _ = call(
        "kinematics", "fk", "--lengths", _csv(fk_lengths), "--x0", "-0.1,0.1,0.8,0,0,0", "--json"
    )
    assert code == 0
    o = one_json_line(out)
    assert o["converged"] is True
    np.testing.assert_allclose(o["pose"], FK_POSE, atol=1e-9)
    code, _, err = call("kinematics", "fk", "--lengths", _csv(fk_lengths), "--x0", "0,0,1")
    assert code == 2
    assert "--x0" in err


# --- kinematics compare --------------------------------------------------------------------
def test_compare_json_with_figure(tmp_path: Path) -> None:
    r = run("kinematics", "compare", "--grid", "9", "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    o = one_json_line(r.stdout)
    assert o["robot"] == "micarosi_cad"
    assert o["grid"] == 9
    assert o["points"] == 9**3
    assert o["limits_m"] == THESIS_LIMITS
    f = o["fractions"]
    assert len(f) == 4
    assert all(0.0 <= x <= 1.0 for x in f)
    assert all(a <= b for a, b in zip(f, f[1:], strict=False))
    # every fraction is a count over the 729 grid points
    for x in f:
        assert x * 729 == pytest.approx(round(x * 729), abs=1e-9)
    assert 0.0 < o["min_difference_m"] <= o["median_difference_m"] <= o["max_difference_m"]
    # the fraction below the largest limit is consistent with the spread of the differences
    if o["max_difference_m"] < THESIS_LIMITS[0]:
        assert f == [1.0] * 4
    if o["min_difference_m"] >= THESIS_LIMITS[-1]:
        assert f == [0.0] * 4
    fig = Path(o["figure"])
    assert fig.is_file()
    assert fig.parent == tmp_path
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_compare_json_in_process_without_figure(call, tmp_path: Path) -> None:  # noqa: ANN001
    code, out, _ = call("kinematics", "compare", "--grid", "5", "--json")
    assert code == 0
    o = one_json_line(out)
    assert "figure" not in o
    assert o["points"] == 125
    assert o["limits_m"] == THESIS_LIMITS
    # with zero pulley radius the two models agree: every point is below every limit
    data = load_robot("micarosi_cad").with_pulley_radius(0.0).model_dump()
    p = tmp_path / "flat.yaml"
    p.write_text(yaml.safe_dump(data))
    code, out, _ = call("kinematics", "compare", "--robot", str(p), "--grid", "3", "--json")
    assert code == 0
    o = one_json_line(out)
    assert o["fractions"] == [1.0, 1.0, 1.0, 1.0]
    assert o["max_difference_m"] < 1e-12


@pytest.mark.parametrize("grid", ["1", "0", "-3"])
def test_compare_grid_too_small(call, grid: str) -> None:  # noqa: ANN001
    code, out, err = call("kinematics", "compare", "--grid", grid, "--json")
    assert code == 2
    assert out == ""
    assert "--grid" in err


def test_compare_grid_one_subprocess() -> None:
    r = run("kinematics", "compare", "--grid", "1")
    assert r.returncode == 2
    assert "--grid" in r.stderr
    assert "Traceback" not in r.stderr


def test_the_service_socket_turns_nagle_off_on_every_connection() -> None:
    """``cdpr serve`` hands uvicorn its own listening socket; asyncio sets TCP_NODELAY on
    accepted connections only when that socket's protocol is IPPROTO_TCP.  Without it each
    REST response waited for the client's delayed ACK (measured: 44 ms per GET, 1.9 ms with)."""
    import asyncio
    import socket

    from server.serve import bind

    async def check() -> int:
        sock = bind("127.0.0.1", 0)
        seen: asyncio.Future[int] = asyncio.get_running_loop().create_future()

        def on_connect(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            conn = writer.get_extra_info("socket")
            seen.set_result(conn.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY))
            writer.close()

        server = await asyncio.start_server(on_connect, sock=sock)
        _, w = await asyncio.open_connection(*sock.getsockname()[:2])
        value = await asyncio.wait_for(seen, 10)
        w.close()
        server.close()
        await server.wait_closed()
        return value

    assert asyncio.run(check()) != 0
