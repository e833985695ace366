"""The ``cdpr`` command line.

``cdpr info``                  summary of a robot description
``cdpr kinematics ik``         cable lengths and structure matrix of a pose
``cdpr kinematics fk``         pose of measured cable lengths
``cdpr kinematics compare``    simplified vs pulley kinematics over the workspace (§4.2.2)
``cdpr workspace``             the wrench-feasible workspace, its volume, mesh and figure
``cdpr scenario list|run``     the simulation experiments (``scenarios/``); ``run`` takes
                               ``--drive sim|canopen`` and ``--can-interface``,
                               ``--can-channel``, ``--can-bitrate`` (``drivers.factory``)
``cdpr sweep``                 a campaign (grid / Monte-Carlo) over a scenario's parameters,
                               local process pool or Ray (``scenarios.campaign``)
``cdpr serve``                 the service (``server.serve``); starts the console too
``cdpr console``               the viser operator console of a running service (``console.app``)
``cdpr calibrate``             kinematic calibration and drivetrain identification
                               (``calibration.kinematic``, ``calibration.drivetrain``)
``cdpr diagnose``              the discrepancy workflow: where a recording and the model
                               disagree, which effect is missing (``calibration.diagnose``)

Every command takes ``--json`` and then prints one JSON object on stdout.  Errors
go to stderr with exit code 2 (bad input) or 1 (a computation that did not succeed,
such as a forward kinematics that did not converge).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from cdpr.arguments import EXIT_FAILED, EXIT_USAGE, UsageError
from cdpr.config import RobotConfig, RobotConfigError, load_robot, preset_names
from cdpr.kinematics import ForwardKinematics, cable_lengths, jacobian

_VALUE_OPTIONS = ("--pose", "--lengths", "--x0", "--wrench", "--orientation", "--orientation-range")


def _floats(text: str, name: str, count: int | None = None) -> list[float]:
    try:
        vals = [float(t) for t in text.replace(" ", "").split(",") if t != ""]
    except ValueError:
        raise UsageError(f"{name}: expected comma-separated numbers, got {text!r}") from None
    if count is not None and len(vals) != count:
        raise UsageError(f"{name}: expected {count} values, got {len(vals)}")
    if not all(math.isfinite(v) for v in vals):
        raise UsageError(f"{name}: values must be finite, got {text!r}")
    return vals


def _robot(name: str) -> RobotConfig:
    return load_robot(name)


def _out_dir(path: str | None) -> Path | None:
    """The output directory of ``--out``, created; a clear error when it cannot be."""
    if path is None:
        return None
    d = Path(path)
    if d.exists() and not d.is_dir():
        raise UsageError(f"--out: {path} exists and is not a directory")
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"--out: cannot create {path}: {e.strerror}") from None
    return d


def _emit(obj: dict[str, Any]) -> None:
    print(json.dumps(obj, allow_nan=False))


def cmd_info(args: argparse.Namespace, con: Console) -> int:
    if args.list:
        if args.json:
            _emit({"presets": preset_names()})
        else:
            for n in preset_names():
                con.print(n)
        return 0
    robot = _robot(args.robot)
    s = robot.summary()
    if args.json:
        _emit(s)
        return 0
    t = Table(title=f"robot {robot.name}", show_header=False)
    t.add_column("key", style="bold")
    t.add_column("value")
    for k, v in s.items():
        t.add_row(k, json.dumps(v) if not isinstance(v, str) else v)
    con.print(t)
    at = Table(title="anchor points a_i (K_W) and platform points b_i (K_P) [m]")
    for col in ("cable", "a_x", "a_y", "a_z", "b_x", "b_y", "b_z", "pulley r_C"):
        at.add_column(col, justify="right")
    for i in range(robot.m):
        at.add_row(
            str(i + 1),
            *(f"{v:.4f}" for v in robot.a[i]),
            *(f"{v:.4f}" for v in robot.b[i]),
            f"{robot.pulley_radii[i]:.4f}",
        )
    con.print(at)
    return 0


def cmd_ik(args: argparse.Namespace, con: Console) -> int:
    robot = _robot(args.robot)
    pose = np.array(_floats(args.pose, "--pose", 6))
    if args.deg:
        pose[3:] = np.radians(pose[3:])
    ls = cable_lengths(pose, robot, "simplified")
    le = cable_lengths(pose, robot, "extended")
    J = jacobian(pose, robot, args.model)
    out = {
        "robot": robot.name,
        "pose": pose.tolist(),
        "lengths_simplified": ls.tolist(),
        "lengths_extended": le.tolist(),
        # the Jacobian J of (2.13), rows = cables: l_dot = J twist, cable wrench = -J^T f
        "structure_matrix_model": args.model,
        "structure_matrix": J.tolist(),
    }
    if args.json:
        _emit(out)
        return 0
    t = Table(title=f"{robot.name}: inverse kinematics at pose {np.round(pose, 6).tolist()}")
    for col in ("cable", "l simplified [m]", "l extended [m]", "diff [mm]"):
        t.add_column(col, justify="right")
    for i in range(robot.m):
        t.add_row(str(i + 1), f"{ls[i]:.6f}", f"{le[i]:.6f}", f"{(ls[i] - le[i]) * 1e3:.3f}")
    con.print(t)
    jt = Table(title=f"Jacobian J ({args.model}), rows = cables: l_dot = J [r_dot; omega]")
    for col in ("cable", "x", "y", "z", "wx", "wy", "wz"):
        jt.add_column(col, justify="right")
    for i in range(robot.m):
        jt.add_row(str(i + 1), *(f"{v:+.5f}" for v in J[i]))
    con.print(jt)
    return 0


def cmd_fk(args: argparse.Namespace, con: Console) -> int:
    robot = _robot(args.robot)
    lengths = _floats(args.lengths, "--lengths", robot.m)
    if any(v <= 0 for v in lengths):
        raise UsageError("--lengths: cable lengths must be > 0")
    x0 = None
    if args.x0 is not None:
        x0 = np.array(_floats(args.x0, "--x0", 6))
    fk = ForwardKinematics(robot, args.model, residual_tol=args.tol)
    res = fk.solve(lengths, x0)
    out = {"robot": robot.name, "model": args.model, **res.to_dict()}
    if args.json:
        _emit(out)
    else:
        p = res.pose
        if res.converged:
            con.print(f"[bold green]converged[/] in {res.iterations} iterations ({res.reason})")
        else:
            con.print(
                f"[bold red]did not converge[/] ({res.reason}) after {res.iterations} iterations: "
                "the lengths are inconsistent with this robot; no pose is reported as valid"
            )
        con.print(f"position r = [{p[0]:.6f}, {p[1]:.6f}, {p[2]:.6f}] m")
        deg = np.degrees(p[3:])
        con.print(f"roll, pitch, yaw = [{deg[0]:.4f}, {deg[1]:.4f}, {deg[2]:.4f}] deg")
        con.print(f"RMS length residual = {res.residual:.3e} m, max = {res.max_residual:.3e} m")
    return 0 if res.converged else EXIT_FAILED


def cmd_compare(args: argparse.Namespace, con: Console) -> int:
    from scenarios.kinematic_accuracy import compare, plot

    robot = _robot(args.robot)
    if args.grid < 2:
        raise UsageError(f"--grid: must be >= 2, got {args.grid}")
    res, pos, dmax = compare(robot, args.grid)
    out = res.to_dict()
    d = _out_dir(args.out)
    if d is not None:
        fig = plot(res, pos, dmax, robot, d / "kinematics_compare.png")
        out["figure"] = str(fig)
    if args.json:
        _emit(out)
        return 0
    con.print(
        f"{robot.name}: {res.points} positions on a {args.grid}^3 grid over "
        f"{robot.workspace.min} .. {robot.workspace.max} m, zero orientation ({res.seconds:.2f} s)"
    )
    t = Table(title="largest |l - l_ext| over the cables")
    t.add_column("limit [mm]", justify="right")
    t.add_column("fraction of grid below", justify="right")
    for lim, f in zip(res.limits_m, res.fractions, strict=True):
        t.add_row(f"{lim * 1e3:.3f}", f"{100 * f:.1f} %")
    con.print(t)
    con.print(
        f"difference: min {res.min_difference_m * 1e3:.3f} mm, median "
        f"{res.median_difference_m * 1e3:.3f} mm, max {res.max_difference_m * 1e3:.3f} mm"
    )
    if "figure" in out:
        con.print(f"figure: {out['figure']}")
    return 0


def cmd_workspace(args: argparse.Namespace, con: Console) -> int:
    from cdpr.workspace import surface_mesh, workspace_grid, write_obj

    robot = _robot(args.robot)
    if args.grid < 2:
        raise UsageError(f"--grid: must be >= 2, got {args.grid}")
    if robot.m < 6:
        raise UsageError(
            f"--robot: the wrench-feasible workspace needs >= 6 cables, {robot.name} has {robot.m}"
        )
    margin = None if args.wrench is None else _floats(args.wrench, "--wrench", 6)
    if margin is not None and any(v < 0 for v in margin):
        raise UsageError("--wrench: half widths must be >= 0")
    ori = np.array(_floats(args.orientation, "--orientation", 3))
    rng = (
        None
        if args.orientation_range is None
        else np.array(_floats(args.orientation_range, "--orientation-range", 3))
    )
    if args.deg:
        ori = np.radians(ori)
        rng = None if rng is None else np.radians(rng)
    if rng is not None and np.any(rng < 0):
        raise UsageError("--orientation-range: half widths must be >= 0")
    res = workspace_grid(robot, args.grid, orientation=ori, orientation_range=rng, margin=margin)
    out = res.to_dict()
    out["robot"] = robot.name
    d = _out_dir(args.out)
    if d is not None:
        verts: Any
        faces: Any
        try:
            verts, faces = surface_mesh(res.margin, res.axes)
            mesh = d / "workspace.obj"
            write_obj(str(mesh), verts, faces, f"robot {robot.name}, {args.grid}^3 grid")
            out["mesh"] = str(mesh)
        except ValueError:
            verts = faces = None
        out["figure"] = str(_plot_workspace(res, robot, verts, faces, d / "workspace.png"))
    if args.json:
        _emit(out)
        return 0
    con.print(
        f"{robot.name}: wrench-feasible workspace on a {args.grid}^3 grid "
        f"({res.poses} poses, {res.seconds:.2f} s)"
    )
    con.print(f"feasible fraction {100 * res.feasible_fraction:.1f} %, volume {res.volume_m3:.4f} m^3")
    for key in ("mesh", "figure"):
        if key in out:
            con.print(f"{key}: {out[key]}")
    return 0


def _plot_workspace(res: Any, robot: RobotConfig, verts: Any, faces: Any, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = plt.figure(figsize=(13, 6))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    if verts is not None:
        ax.add_collection3d(Poly3DCollection(verts[faces], alpha=0.35, facecolor="tab:red", edgecolor="none"))
    a = robot.a
    ax.scatter(*a.T, c="k", marker="^", s=30, label="anchors a_i")
    lo, hi = np.minimum(a.min(0), [x[0] for x in res.axes]), np.maximum(a.max(0), [x[-1] for x in res.axes])
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"feasible region: {res.volume_m3:.3f} m^3 ({100 * res.feasible_fraction:.0f} % of the box)")
    ax.legend(loc="upper left")
    ax2 = fig.add_subplot(1, 2, 2)
    k = len(res.axes[2]) // 2
    im = ax2.pcolormesh(res.axes[0], res.axes[1], res.margin[:, :, k].T, cmap="RdYlGn", shading="auto",
                        vmin=-abs(res.margin).max(), vmax=abs(res.margin).max())  # fmt: skip
    ax2.contour(res.axes[0], res.axes[1], res.margin[:, :, k].T, levels=[0.0], colors="k")
    fig.colorbar(im, ax=ax2, label="capacity margin")
    ax2.set_aspect("equal")
    ax2.set_xlabel("x [m]")
    ax2.set_ylabel("y [m]")
    ax2.set_title(f"capacity margin at z = {res.axes[2][k]:.3f} m (black: boundary)")
    fig.suptitle(
        f"{robot.name}: wrench-feasible workspace, "
        f"tensions in [{robot.tension.min:g}, {robot.tension.max:g}] N"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def cmd_scenario_list(args: argparse.Namespace, con: Console) -> int:
    from scenarios.runner import scenarios

    all_ = scenarios()
    if args.json:
        _emit({"scenarios": {n: {"summary": s.summary, "robot": s.default_robot} for n, s in all_.items()}})
        return 0
    t = Table(title="scenarios")
    t.add_column("name", style="bold")
    t.add_column("default robot")
    t.add_column("what it shows")
    for n, s in all_.items():
        t.add_row(n, s.default_robot, s.summary)
    con.print(t)
    return 0


def _drive_scenarios() -> list[Any]:
    from scenarios.runner import scenarios

    return [s for s in scenarios().values() if s.takes_drive]


def cmd_scenario_run(args: argparse.Namespace, con: Console) -> int:
    import time

    from scenarios.runner import get

    try:
        sc = get(args.name)
    except KeyError as e:
        raise UsageError(str(e.args[0])) from None
    from drivers.cia402 import DriveConfigError
    from drivers.factory import DriveSpec

    robot = _robot(args.robot or sc.default_robot)
    channels = tuple(c for c in (args.can_channel or "").split(",") if c.strip())
    can_given = args.can_interface is not None or channels or args.can_bitrate is not None
    try:
        spec = DriveSpec(
            kind=args.drive, interface=args.can_interface, channels=channels, bitrate=args.can_bitrate,
            record=args.record,
        )
        kind = spec.resolved_kind(robot)
    except DriveConfigError as e:
        raise UsageError(f"--drive: {e}") from None
    if can_given and kind != "canopen":
        raise UsageError("--can-interface, --can-channel and --can-bitrate need --drive canopen")
    if args.record is not None and not sc.takes_drive:
        raise UsageError(
            f"--record: scenario '{sc.name}' integrates its model directly and has no drive to record "
            "(scenarios with a drive: " + ", ".join(s.name for s in _drive_scenarios()) + ")"
        )
    out = _out_dir(args.out)
    err = Console(stderr=True)
    err.print(f"running scenario [bold]{sc.name}[/] on {robot.name} (seed {args.seed}, drive {kind}) ...")
    t0 = time.perf_counter()
    try:
        chosen = spec if (args.drive or can_given or args.record) else None
        res = sc.execute(robot, args.seed, out, drive=chosen)
    except DriveConfigError as e:
        raise UsageError(f"drive configuration: {e}") from None
    except FileExistsError as e:
        raise UsageError(f"--record: {e}") from None
    except ValueError as e:
        if "has no drive" in str(e):
            raise UsageError(str(e)) from None
        raise
    d = res.to_dict()
    d["drive"] = kind
    d["wall_time_s"] = time.perf_counter() - t0
    if args.record is not None:
        from drivers.recording import RecordingDrive

        d["recording"] = str(RecordingDrive.path_of(args.record))
    if not args.json:
        t = Table(title=f"scenario {sc.name} on {robot.name}: {'passed' if res.passed else 'FAILED'}")
        t.add_column("metric", style="bold")
        t.add_column("value", justify="right")
        for k, v in res.metrics.items():
            # numbers as numbers; grouped metrics (e.g. per load case) as compact JSON
            t.add_row(k, f"{v:.6g}" if isinstance(v, int | float) else escape(json.dumps(v, default=float)))
        con.print(t)
        for f in res.figures:
            con.print(f"figure: {f}")
        con.print(res.notes)
    else:
        _emit(d)
    return 0 if res.passed else EXIT_FAILED


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="cdpr",
        description="Toolkit for cable-driven parallel robots (SI units; angles in radians unless --deg).",
    )
    sub = p.add_subparsers(dest="command", required=True)

    pi = sub.add_parser("info", help="summary of a robot description")
    pi.add_argument("--robot", default="micarosi", help="preset name or YAML file")
    pi.add_argument("--list", action="store_true", help="list the shipped presets")
    pi.add_argument("--json", action="store_true", help="print one JSON object")
    pi.set_defaults(func=cmd_info)

    pk = sub.add_parser("kinematics", help="inverse/forward kinematics and model comparison")
    ksub = pk.add_subparsers(dest="kin_command", required=True)

    pik = ksub.add_parser("ik", help="cable lengths and structure matrix of a pose")
    pik.add_argument("--robot", default="micarosi")
    pik.add_argument("--pose", required=True, help="x,y,z,roll,pitch,yaw (m, rad or --deg)")
    pik.add_argument("--deg", action="store_true", help="angles of --pose in degrees")
    pik.add_argument(
        "--model",
        choices=("simplified", "extended"),
        default="simplified",
        help="model of the printed Jacobian",
    )
    pik.add_argument("--json", action="store_true")
    pik.set_defaults(func=cmd_ik)

    pfk = ksub.add_parser("fk", help="pose of measured cable lengths (Levenberg-Marquardt)")
    pfk.add_argument("--robot", default="micarosi")
    pfk.add_argument("--lengths", required=True, help="l1,...,lm in m")
    pfk.add_argument(
        "--x0", default=None, help="initial pose x,y,z,roll,pitch,yaw (default: box guess (2.16))"
    )
    pfk.add_argument("--model", choices=("simplified", "extended"), default="simplified")
    pfk.add_argument("--tol", type=float, default=1e-4, help="RMS residual tolerance in m")
    pfk.add_argument("--json", action="store_true")
    pfk.set_defaults(func=cmd_fk)

    pc = ksub.add_parser("compare", help="simplified vs extended kinematics (thesis §4.2.2)")
    pc.add_argument("--robot", default="micarosi_cad")
    pc.add_argument("--grid", type=int, default=21, help="points per axis")
    pc.add_argument("--out", default=None, help="directory for the figure")
    pc.add_argument("--json", action="store_true")
    pc.set_defaults(func=cmd_compare)

    pw = sub.add_parser("workspace", help="wrench-feasible workspace (hyperplane shifting)")
    pw.add_argument("--robot", default="micarosi")
    pw.add_argument("--grid", type=int, default=20, help="points per axis over the robot's workspace box")
    pw.add_argument(
        "--wrench", default=None,
        help="half widths fx,fy,fz,mx,my,mz (N, N m) of the extra wrenches the cables must "
        "resist beside gravity; default 10 %% of the weight and that times the platform radius",
    )  # fmt: skip
    pw.add_argument("--orientation", default="0,0,0", help="roll,pitch,yaw of the platform")
    pw.add_argument(
        "--orientation-range", default=None, help="half widths: feasible for all orientations in the box"
    )
    pw.add_argument("--deg", action="store_true", help="orientations in degrees")
    pw.add_argument("--out", default=None, help="directory for workspace.obj and workspace.png")
    pw.add_argument("--json", action="store_true")
    pw.set_defaults(func=cmd_workspace)

    ps = sub.add_parser("scenario", help="run the simulation experiments")
    ssub = ps.add_subparsers(dest="scenario_command", required=True)
    psl = ssub.add_parser("list", help="list the scenarios")
    psl.add_argument("--json", action="store_true")
    psl.set_defaults(func=cmd_scenario_list)
    psr = ssub.add_parser("run", help="run one scenario; exit code 1 when its acceptance criteria fail")
    psr.add_argument("name")
    psr.add_argument("--robot", default=None, help="preset or YAML file (default: the scenario's)")
    psr.add_argument("--out", default=None, help="directory for the figures")
    psr.add_argument("--seed", type=int, default=0)
    psr.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    psr.add_argument(
        "--drive", choices=("sim", "canopen"), default=None,
        help="simulated drive, or CiA 402 drives over CANopen (default: the robot file's drive.kind, or sim)",
    )  # fmt: skip
    psr.add_argument(
        "--can-interface", default=None,
        help="python-can interface of the CAN buses (socketcan, pcan, ...); default: the robot file's, "
        "else virtual buses with simulated CiA 402 nodes",
    )  # fmt: skip
    psr.add_argument("--can-channel", default=None, help="CAN channel(s), comma-separated, one per bus")
    psr.add_argument("--can-bitrate", type=int, default=None, help="bit rate of every bus in bit/s")
    psr.add_argument(
        "--record", default=None, metavar="FILE",
        help="record every cycle of the scenario's drive into FILE.cdpr (docs/recording-format.md)",
    )  # fmt: skip
    psr.set_defaults(func=cmd_scenario_run)

    from scenarios.campaign import add_parser as add_sweep
    from server.serve import add_parser as add_serve

    add_sweep(sub)
    add_serve(sub)
    from console.app import add_parser as add_console  # the console's own options; it never imports server

    add_console(sub)
    from calibration.kinematic import add_parser as add_calibrate

    add_calibrate(sub)
    from calibration.diagnose import add_parser as add_diagnose

    add_diagnose(sub)
    return p


def _join_values(argv: Sequence[str]) -> list[str]:
    """Let ``--pose -0.1,0,1,...`` through: argparse would take ``-0.1,...`` for an option."""
    out: list[str] = []
    it = iter(argv)
    for tok in it:
        if tok in _VALUE_OPTIONS:
            nxt = next(it, None)
            out.append(tok if nxt is None else f"{tok}={nxt}")
        else:
            out.append(tok)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cdpr`` command; returns the exit code."""
    args = build_parser().parse_args(_join_values(sys.argv[1:] if argv is None else argv))
    con = Console()
    err = Console(stderr=True)
    try:
        return int(args.func(args, con))
    except (RobotConfigError, UsageError) as e:
        err.print(f"[bold red]error:[/] {escape(str(e))}", markup=True, highlight=False)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
