"""The console's panels: e-stop, connection and lifecycle, mode, trajectories and the
waypoint editor, gain tuning, view toggles, the event log and the live plots.

Layout: the main panel (docked right) has the **E-STOP** button at its top, above a
status block and four tabs (*Operate*, *Tune*, *View*, *Events*) kept short enough that
the button never scrolls away; the plots sit in a panel of their own (docked left).

Threads: viser calls the widget callbacks on its thread pool; they never wait for the
service but queue the request on the :class:`~console.client.CommandQueue` (one
worker, newest-wins per key), whose jobs write their result back into the panels.
The e-stop is the exception: it is sent at once, from the callback, past the queue.
The render loop (:mod:`console.app`) calls :meth:`OperatorPanels.update_status`,
:meth:`OperatorPanels.update_plots` and :meth:`OperatorPanels.add_events`; the widgets'
setters send only changed values.

View-only (no token, or a token the service refused): every widget that would change
something is disabled, a banner says why, and :class:`~console.client.ServiceClient`
refuses mutating requests itself.  The e-stop stays enabled: the service accepts it
from anyone who can reach it, and an operator station that cannot stop the robot
would be worse than useless.
"""

from __future__ import annotations

import html
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from cdpr.config import RobotConfig
from cdpr.telemetry import StateMessage
from console.client import CommandQueue, RequestRefused, ServiceClient, ServiceUnreachable, ViewOnlyError
from console.feed import FeedStatus
from console.scene import RobotScene
from console.tuning import SLIDERS, ShownValues, apply_slider, mu, same_gains, slider_range, slider_values
from console.waypoints import (
    HEADER,
    EditorError,
    circle_points,
    format_points,
    parse_points,
    preview_path,
    trajectory_request,
)

__all__ = ["OperatorPanels", "PlotHistory", "describe_error"]

_NONE = "(none)"
_KINDS = ("waypoints, smooth", "waypoints, stop", "samples")
_LIFECYCLE_COLOUR = {"active": "#1a7f37", "inactive": "#9a6700", "fault": "#cf222e", "stopped": "#6e7781"}
_CABLE_COLOURS = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)


def describe_error(exc: BaseException) -> str:
    """One line for the GUI about a failed request."""
    if isinstance(exc, RequestRefused):
        return f"refused by the service ({exc.status}): {exc.detail}"
    if isinstance(exc, ViewOnlyError):
        return f"view-only: {exc}"
    if isinstance(exc, ServiceUnreachable):
        return f"service unreachable: {exc}"
    if isinstance(exc, EditorError):
        return f"editor: {exc}"
    return f"{exc.__class__.__name__}: {exc}"


class PlotHistory:
    """The last ``window`` seconds of the plotted signals, one sample per new state.

    Columns: service time ``t`` s, position error mm, orientation error mrad, the
    tensions (m) N and the adapted gains ``Lambda_1`` (6)."""

    def __init__(self, m: int, window: float = 10.0, max_samples: int = 2000) -> None:
        self.m = m
        self.window = window
        self.rows: deque[np.ndarray] = deque(maxlen=max_samples)
        self.version = 0

    def append(self, s: StateMessage) -> None:
        """Add the sample of ``s`` (non-finite values become NaN)."""
        f = np.full(self.m, np.nan)
        ten = np.asarray(s.tensions, dtype=float)[: self.m]
        f[: len(ten)] = ten
        lam = np.full(6, np.nan)
        l1 = np.asarray(s.lambda1 or [], dtype=float)[:6]
        lam[: len(l1)] = l1
        if self.rows and s.t < self.rows[-1][0]:  # the service restarted: start over
            self.rows.clear()
        row = np.r_[s.t, 1e3 * _num(s.pos_error), 1e3 * _num(s.orient_error), f, lam]
        self.rows.append(row)
        while self.rows and self.rows[-1][0] - self.rows[0][0] > self.window:
            self.rows.popleft()
        self.version += 1

    def columns(self) -> np.ndarray:
        """The samples as an array (columns, N); at least two samples so a plot has data."""
        if len(self.rows) >= 2:
            return np.array(self.rows).T
        return np.zeros((3 + self.m + 6, 2))


def _num(x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return math.nan
    return v


def _fmt_vec(v: Any, digits: int = 3) -> str:
    return ", ".join(f"{float(x):.{digits}g}" for x in v)


class OperatorPanels:
    """All panels of one console (see the module docstring).

    Parameters
    ----------
    server : the ``viser.ViserServer``
    robot : the robot file in use
    client : REST client (with or without token)
    commands : the request queue
    scene : the 3D scene (trail, planned path, workspace toggles)
    view_only_reason : ``None`` when the console may operate, else why not
    api, zenoh : where the service is (shown in the status)
    """

    def __init__(
        self,
        server: Any,
        robot: RobotConfig,
        client: ServiceClient,
        commands: CommandQueue,
        scene: RobotScene,
        *,
        view_only_reason: str | None,
        api: str,
        zenoh: str,
    ) -> None:
        import viser

        self.server, self.robot, self.client, self.commands, self.scene = (
            server,
            robot,
            client,
            commands,
            scene,
        )
        self.view_only = view_only_reason is not None
        self.api, self.zenoh = api, zenoh
        self.sample_time = float(robot.sample_times.control)
        self.applied: dict[str, Any] | None = None  # gains the service reported last
        self.desired: dict[str, Any] | None = None  # gains the sliders ask for, not yet applied
        self._gains_lock = threading.Lock()
        self._shown = ShownValues()  # what each gain control shows, as far as the console knows
        self.latest: StateMessage | None = None
        self.stored: dict[int, dict[str, Any]] = {}
        self.own_requests: dict[int, dict[str, Any]] = {}
        self.events: deque[dict[str, Any]] = deque(maxlen=200)
        self._events_version = 0
        self._events_shown = -1
        self._status_t = 0.0
        self._plots_t = 0.0
        self._plots_shown = -1
        ro = self.view_only
        gui = server.gui
        gui.configure_theme(
            control_width="large", show_share_button=False, dark_mode=False, titlebar_content=None
        )
        gui.set_panel_label(f"cdpr console: {robot.name}")
        # ---- always on top: the e-stop, the view-only banner, the status ---------------
        self.estop = gui.add_button(
            "E-STOP",
            color="red",
            icon=viser.Icon.ALERT_OCTAGON,
            hint="POST /estop: drives deactivated within two cycles; reset in Operate",
        )
        self.estop.on_click(lambda _: self._estop())
        self.banner = gui.add_markdown(
            f"**View-only**: {html.escape(view_only_reason or '')}. Nothing can be changed from this "
            "console; E-STOP still works (the service takes it from anyone).",
            visible=ro,
        )
        # two blocks: what changes rarely (lifecycle, mode, trajectory) and the live numbers,
        # so a slow browser still gets a stable element for the former
        self.status = gui.add_html("<div>waiting for the first state ...</div>")
        self.live = gui.add_html("")
        tabs = gui.add_tab_group()
        # ---- Operate ------------------------------------------------------------------------
        with tabs.add_tab("Operate", viser.Icon.STEERING_WHEEL):
            with gui.add_folder("Mode"):
                self.b_activate = gui.add_button("Activate", disabled=ro, hint="PUT /mode lifecycle=active")
                self.b_deactivate = gui.add_button(
                    "Deactivate", disabled=ro, hint="PUT /mode lifecycle=inactive"
                )
                self.b_reset = gui.add_button("Reset fault", disabled=ro, hint="PUT /mode lifecycle=reset")
                self.output = gui.add_dropdown(
                    "output", ("torque", "position"), disabled=ro, hint="PUT /mode output"
                )
                self.mode_result = gui.add_markdown("")
            with gui.add_folder("Trajectories"):
                self.t_select = gui.add_dropdown("stored", (_NONE,), disabled=False)
                self.b_start = gui.add_button(
                    "Start", disabled=ro, color="green", hint="POST /trajectories/{id}/start"
                )
                self.b_stop = gui.add_button("Stop (hold)", disabled=ro, hint="POST /stop")
                self.traj_result = gui.add_markdown("")
            with gui.add_folder("Waypoint editor", expand_by_default=False):
                self.e_text = gui.add_text(
                    "points",
                    HEADER + "\n",
                    multiline=True,
                    disabled=ro,
                    hint="t [s], x, y, z [m], roll, pitch, yaw [deg]; one line each",
                )
                self.e_kind = gui.add_dropdown("kind", _KINDS, disabled=ro)
                self.e_name = gui.add_text("name", "", disabled=ro)
                self.b_add_pose = gui.add_button("Add current pose", disabled=ro)
                self.b_circle = gui.add_button(
                    "Circle (4.33) from here", disabled=ro, hint="r = 0.15 m, omega = 0.5 rad/s, as samples"
                )
                self.b_upload = gui.add_button("Upload (validated by the service)", disabled=ro)
                self.editor_result = gui.add_markdown("")
        # ---- Tune ---------------------------------------------------------------------------
        with tabs.add_tab("Tune", viser.Icon.ADJUSTMENTS):
            self.sliders: dict[str, Any] = {}
            for spec in SLIDERS:
                lo, hi = spec.lo, spec.hi
                h = gui.add_slider(
                    spec.label,
                    min=lo,
                    max=hi,
                    step=spec.step,
                    initial_value=lo,
                    disabled=True,
                    hint=spec.hint,
                )
                h.on_update(self._slider_cb(spec.key))
                self.sliders[spec.key] = h
            self.g_reference = gui.add_dropdown(
                "tension reference",
                ("lower", "mean", "upper"),
                disabled=True,
                hint="reference of the tension distribution",
            )
            self.g_reference.on_update(self._field_cb("tension_reference", str))
            self.g_drum = gui.add_checkbox("drum inertia feed-forward", False, disabled=True)
            self.g_drum.on_update(self._field_cb("drum_inertia", bool))
            self.g_stretch = gui.add_checkbox("stretch compensation", False, disabled=True)
            self.g_stretch.on_update(self._field_cb("stretch_compensation", bool))
            self.g_friction_ff = gui.add_checkbox(
                "friction feed-forward", False, disabled=True,
                hint="drivetrain friction of the robot file at the reference speed (torque mode)",
            )  # fmt: skip
            self.g_friction_ff.on_update(self._field_cb("friction_feedforward", bool))
            self.g_friction = gui.add_checkbox(
                "friction compensation", False, disabled=True,
                hint="adaptive static-friction compensation (3.14)-(3.15), position mode only",
            )  # fmt: skip
            self.g_friction.on_update(self._field_cb("friction_compensation", bool))
            self.gains_result = gui.add_markdown("")
            self.gains_echo = gui.add_html("")
        # ---- View ---------------------------------------------------------------------------
        with tabs.add_tab("View", viser.Icon.EYE):
            self.v_workspace = gui.add_checkbox(
                "workspace surface",
                False,
                disabled=True,
                hint="wrench-feasible workspace, computed once per robot",
            )
            self.v_workspace.on_update(lambda _: scene.set_workspace_visible(self.v_workspace.value))
            self.workspace_info = gui.add_markdown("workspace surface: computing ...")
            self.v_trail = gui.add_checkbox("trail", True)
            self.v_trail.on_update(lambda _: setattr(scene.trail_handle, "visible", self.v_trail.value))
            self.b_clear_trail = gui.add_button("Clear trail")
            self.b_clear_trail.on_click(lambda _: scene.trail.clear())
            self.v_labels = gui.add_checkbox("tension labels", True)
            self.v_labels.on_update(lambda _: setattr(scene, "show_labels", self.v_labels.value))
            self.v_ghost = gui.add_checkbox("reference ghost", True)
            self.v_ghost.on_update(lambda _: setattr(scene.reference, "visible", self.v_ghost.value))
            self.v_planned = gui.add_checkbox("planned path", True)
            self.v_planned.on_update(lambda _: self._show_planned())
            gui.add_html(scene.scale.legend_html())
        # ---- Events -------------------------------------------------------------------------
        with tabs.add_tab("Events", viser.Icon.LIST):
            self.event_log = gui.add_html("<div>no events yet</div>")
        # ---- plots, in a panel of their own -------------------------------------------------
        self.plot_panel = gui.add_panel()
        with self.plot_panel.add_tab("Plots", viser.Icon.CHART_LINE):
            self._make_plots()
        gui.main_panel.dock_right()
        gui.main_panel.set_width(400)
        self.plot_panel.dock_left()
        self.plot_panel.set_width(360)
        # ---- callbacks of the operating widgets ---------------------------------------------
        self.b_activate.on_click(lambda _: self._mode(lifecycle="active"))
        self.b_deactivate.on_click(lambda _: self._mode(lifecycle="inactive"))
        self.b_reset.on_click(lambda _: self._mode(lifecycle="reset"))
        self.output.on_update(self._output_changed)
        self.t_select.on_update(lambda _: self._show_planned())
        self.b_start.on_click(lambda _: self._start())
        self.b_stop.on_click(lambda _: self._submit("stop", self._stop_job, self.traj_result))
        self.e_text.on_update(lambda _: self._preview_editor())
        self.e_kind.on_update(lambda _: self._preview_editor())
        self.b_add_pose.on_click(lambda _: self._add_pose())
        self.b_circle.on_click(lambda _: self._circle())
        self.b_upload.on_click(lambda _: self._upload())

    # ---- plots ---------------------------------------------------------------------------
    def _make_plots(self) -> None:
        gui, m = self.server.gui, self.robot.m
        empty = np.zeros(2)
        x_scale = {"x": {"time": False}}
        common: dict[str, Any] = {"aspect": 1.6, "scales": x_scale, "legend": {"show": True, "live": False}}
        self.plot_error = gui.add_uplot(
            (empty, empty, empty),
            (
                {"label": "t [s]"},
                {"label": "position [mm]", "stroke": "#d62728", "width": 1.5},
                {"label": "orientation [mrad]", "stroke": "#1f77b4", "width": 1.5},
            ),
            title="tracking error",
            **common,
        )
        self.plot_tension = gui.add_uplot(
            (empty, *([empty] * m)),
            (
                {"label": "t [s]"},
                *({"label": f"f{i + 1}", "stroke": _CABLE_COLOURS[i % 10], "width": 1.2} for i in range(m)),
            ),
            title=f"cable tensions [N] (limits {self.robot.tension.min:g} .. {self.robot.tension.max:g})",
            **common,
        )
        names = ("x", "y", "z", "roll", "pitch", "yaw")
        self.plot_gain = gui.add_uplot(
            (empty, *([empty] * 6)),
            (
                {"label": "t [s]"},
                *({"label": n, "stroke": _CABLE_COLOURS[i], "width": 1.2} for i, n in enumerate(names)),
            ),
            title="adapted gain Λ1 (3.34)",
            **common,
        )

    def update_plots(self, hist: PlotHistory, now: float, period: float = 0.25) -> bool:
        """Resend the plots from ``hist`` at most every ``period`` s and only when it has
        new samples; whether they were sent."""
        if now - self._plots_t < period or hist.version == self._plots_shown:
            return False
        self._plots_t, self._plots_shown = now, hist.version
        c = hist.columns()
        t = c[0]
        m = self.robot.m
        self.plot_error.data = (t, c[1], c[2])
        self.plot_tension.data = (t, *c[3 : 3 + m])
        self.plot_gain.data = (t, *c[3 + m : 3 + m + 6])
        return True

    # ---- status --------------------------------------------------------------------------
    def update_status(
        self, state: StateMessage | None, feed: FeedStatus, now: float, period: float = 0.5
    ) -> None:
        """Refresh the status blocks (and the μ echo) at most every ``period`` s; a block
        whose text did not change is not resent."""
        if state is not None:
            self.latest = state
        if now - self._status_t < period:
            return
        self._status_t = now
        s = self.latest
        rest = "reachable" if feed.rest_ok else '<b style="color:#cf222e">unreachable</b>'
        if feed.source == "zenoh":
            src = f"zenoh {feed.zenoh_hz:.0f} Hz"
        elif feed.source == "REST":
            src = "REST polling (no zenoh samples)"
        else:
            src = "nothing received yet"
        stale = feed.age_s > 2.0
        age = (
            f'<b style="color:#cf222e">no state for {feed.age_s:.0f} s</b>'
            if stale
            else f"age {feed.age_s * 1e3:.0f} ms"
        )
        live = [f"<b>service</b> {html.escape(self.api)} {rest}", f"<b>state</b> {src}, {age}"]
        rows = []
        if s is not None:
            colour = "#6e7781" if stale else _LIFECYCLE_COLOUR.get(s.lifecycle, "#000")
            known = "last known: " if stale else ""
            traj = (
                "none"
                if s.trajectory is None
                else f"{html.escape(s.trajectory)} ({100 * _num(s.progress):.0f} %)"
            )
            rows += [
                f"<b>lifecycle</b> {known}"
                f'<b style="color:{colour}">{html.escape(s.lifecycle.upper())}</b> &middot; '
                f"<b>mode</b> {html.escape(s.mode)} &middot; <b>status</b> {html.escape(s.status)}",
                f"<b>trajectory</b> {traj}",
            ]
            if self.view_only:
                rows.append('<b style="color:#9a6700">VIEW-ONLY</b>')
            live.append(
                f"<b>tracking</b> {1e3 * _num(s.pos_error):.3f} mm, "
                f"{math.degrees(_num(s.orient_error)):.4f}&deg; &middot; <b>t</b> {_num(s.t):.1f} s"
            )
            live.append(
                f"<b>loop</b> late {_num(s.lateness_us):.0f} &micro;s, compute {_num(s.compute_us):.0f} "
                f"&micro;s, {s.overruns} overruns"
            )
            if not self.commands.pending("mode"):
                self.output.value = s.mode if s.mode in ("torque", "position") else self.output.value
            if s.lambda1:
                self.gains_echo.content = self._echo_html(s)
        style = '<div style="font-size:0.85em;line-height:1.45">'
        if rows:
            self.status.content = style + "<br>".join(rows) + "</div>"
        self.live.content = style + "<br>".join(live) + "</div>"

    # ---- events --------------------------------------------------------------------------
    def add_events(self, evs: list[dict[str, Any]]) -> None:
        """Add new events to the log (and react to trajectory and gains changes)."""
        if not evs:
            return
        for ev in evs:
            self.events.append(ev)
            kind = ev.get("kind")
            if kind == "trajectory" or kind == "rejected":
                self.refresh_trajectories()
            elif kind == "gains" and not self.commands.pending("gains"):
                self.refresh_gains()
        self._events_version += 1
        if self._events_version != self._events_shown:
            self._events_shown = self._events_version
            self.event_log.content = self._events_html()

    def _events_html(self) -> str:
        rows = []
        for ev in list(self.events)[::-1][:25]:
            kind = str(ev.get("kind", "?"))
            bad = kind in ("fault", "violation", "error", "estop", "rejected")
            detail = ev.get("reason") or ev.get("state") or ""
            extra = []
            for k in ("check", "action", "state", "slot", "fault", "output"):
                if k in ev and ev[k] is not None and str(ev[k]) != str(detail):
                    extra.append(f"{k}={ev[k]}")
            t = ev.get("t")
            when = f"{float(t):8.2f} s" if isinstance(t, int | float) else ""
            style = ' style="color:#cf222e;font-weight:bold"' if bad else ""
            rows.append(
                f"<div{style}>#{ev.get('seq', '?')} {when} <b>{html.escape(kind)}</b> "
                f"{html.escape(str(detail))} "
                f"<span style='color:#6e7781'>{html.escape(' '.join(extra))}</span></div>"
            )
        return '<div style="font-size:0.8em;font-family:monospace">' + "".join(rows) + "</div>"

    # ---- requests ------------------------------------------------------------------------
    def _submit(self, key: str, job: Callable[[], str], result: Any) -> None:
        """Queue ``job`` (returns the text to show in ``result``, a markdown handle)."""

        def run() -> None:
            try:
                text = job()
            except Exception as exc:  # noqa: BLE001 - shown to the operator
                result.content = f"**{html.escape(describe_error(exc))}**"
            else:
                result.content = html.escape(text)

        self.commands.submit(key, run)

    def _estop(self) -> None:
        try:
            detail = self.client.estop()
        except Exception as exc:  # noqa: BLE001 - shown to the operator
            self.mode_result.content = f"**E-STOP FAILED: {html.escape(describe_error(exc))}**"
            return
        self.mode_result.content = f"**E-STOP sent**: {html.escape(detail)}. Reset fault, then Activate."

    def _mode(self, lifecycle: str | None = None, output: str | None = None) -> None:
        self._submit("mode", lambda: self.client.put_mode(lifecycle, output), self.mode_result)

    def _output_changed(self, event: Any) -> None:
        if event.client is not None:  # not our own echo of the state's mode
            self._mode(output=str(self.output.value))

    def _stop_job(self) -> str:
        return self.client.stop()

    def _selected_id(self) -> int | None:
        v = str(self.t_select.value)
        if v == _NONE:
            return None
        try:
            return int(v.split(":", 1)[0])
        except ValueError:
            return None

    def _start(self) -> None:
        tid = self._selected_id()
        if tid is None:
            self.traj_result.content = "**choose a stored trajectory first**"
            return
        self._submit("start", lambda: self.client.start_trajectory(tid), self.traj_result)

    def refresh_trajectories(self, select: int | None = None) -> None:
        """Re-read ``GET /trajectories`` (queued) and update the dropdown."""

        def run() -> None:
            lst = self.client.trajectories()
            self.stored = {int(t["id"]): t for t in lst}
            opts = [_NONE] + [f"{t['id']}: {t['name']} ({float(t['duration']):.1f} s)" for t in lst]
            current = self.t_select.value
            self.t_select.options = tuple(opts)
            if select is not None:
                self.t_select.value = next(o for o in opts if o.startswith(f"{select}:"))
            elif current in opts:
                self.t_select.value = current
            self._show_planned()

        self.commands.submit("trajectories", run)

    def _show_planned(self) -> None:
        if not self.v_planned.value:
            self.scene.set_planned(None)
            return
        tid = self._selected_id()
        if tid is None:
            self._preview_editor()
            return
        req = self.own_requests.get(tid)
        if req is not None:
            kind, style = req["kind"], req.get("style", "smooth")
            poses = np.asarray(req["poses"], dtype=float)
            self.scene.set_planned(preview_path(poses, kind, style), poses if kind == "waypoints" else None)
        elif tid in self.stored:
            info = self.stored[tid]
            ends = np.array([info["start_pose"], info["end_pose"]], dtype=float)
            self.scene.set_planned(ends, ends)  # the service publishes only the end points

    # ---- editor --------------------------------------------------------------------------
    def _kind_style(self) -> tuple[str, str]:
        k = str(self.e_kind.value)
        if k.startswith("waypoints"):
            return "waypoints", "stop" if k.endswith("stop") else "smooth"
        return "samples", "smooth"

    def _preview_editor(self) -> None:
        if self._selected_id() is not None and self.v_planned.value:
            return  # the selected stored trajectory is shown
        try:
            _, poses = parse_points(str(self.e_text.value))
        except EditorError as exc:
            if str(self.e_text.value).strip() not in ("", HEADER):
                self.editor_result.content = html.escape(str(exc))
            self.scene.set_planned(None)
            return
        kind, style = self._kind_style()
        self.editor_result.content = f"{len(poses)} points (preview; not uploaded)"
        if self.v_planned.value:
            self.scene.set_planned(preview_path(poses, kind, style), poses if kind == "waypoints" else None)

    def _add_pose(self) -> None:
        s = self.latest
        if s is None or not np.all(np.isfinite(np.asarray(s.pose, dtype=float))):
            self.editor_result.content = "**no valid pose yet**"
            return
        text = str(self.e_text.value).rstrip("\n")
        try:
            t, _ = parse_points(text)
            t_next = float(t[-1]) + 2.0
        except EditorError:
            t_next = 0.0
        line = format_points([t_next], [s.pose], header=False)
        self.e_text.value = (text + "\n" if text else "") + line + "\n"

    def _circle(self) -> None:
        s = self.latest
        if s is None:
            self.editor_result.content = "**no pose yet**"
            return
        try:
            t, poses = circle_points(s.pose)
        except EditorError as exc:
            self.editor_result.content = f"**{html.escape(str(exc))}**"
            return
        self.e_kind.value = "samples"
        self.e_name.value = "circle (4.33)"
        self.e_text.value = format_points(t, poses) + "\n"

    def _upload(self) -> None:
        kind, style = self._kind_style()
        try:
            body = trajectory_request(str(self.e_text.value), kind, style, str(self.e_name.value) or None)
        except EditorError as exc:
            self.editor_result.content = f"**{html.escape(str(exc))}**"
            return

        def job() -> str:
            info = self.client.post_trajectory(body)
            tid = int(info["id"])
            self.own_requests[tid] = body
            self.refresh_trajectories(select=tid)
            return f"stored as trajectory {tid} ({float(info['duration']):.1f} s): choose it and press Start"

        self._submit("upload", job, self.editor_result)

    # ---- gains ---------------------------------------------------------------------------
    def refresh_gains(self) -> None:
        """Re-read ``GET /gains`` (queued) and show it on the sliders."""

        def run() -> None:
            g = self.client.gains()
            with self._gains_lock:
                self.applied = g
                if self.desired is not None:
                    return
            self._show_gains(g)

        self.commands.submit("gains-read", run)

    def _show_gains(self, g: dict[str, Any]) -> None:
        vals = slider_values(g)
        for spec in SLIDERS:
            h = self.sliders[spec.key]
            if spec.key not in vals:  # a field this service does not have
                h.visible = False
                continue
            lo, hi = slider_range(spec, vals[spec.key])
            if lo < h.min:
                h.min = lo
            if hi > h.max:
                h.max = hi
            self._shown.show(h, spec.key, vals[spec.key])
            h.disabled = self.view_only
        fields = self._field_handles()
        self._shown.show(fields["tension_reference"], "tension_reference", g["tension_reference"])
        for name in ("drum_inertia", "stretch_compensation", "friction_feedforward", "friction_compensation"):
            self._shown.show(fields[name], name, bool(g.get(name, False)))
        self.g_friction_ff.visible = "friction_feedforward" in g
        self.g_friction.visible = "friction_compensation" in g
        for h in (self.g_reference, self.g_drum, self.g_stretch, self.g_friction_ff, self.g_friction):
            h.disabled = self.view_only
        if self.latest is not None:
            self.gains_echo.content = self._echo_html(self.latest)

    def _echo_html(self, s: StateMessage) -> str:
        g = self.applied
        if g is None:
            return ""
        rows = [
            "<b>applied by the service</b>",
            f"Λ = [{_fmt_vec(g['lam'])}]",
            f"Λ1 floor = [{_fmt_vec(g['lambda1_min'])}], ε = {float(g['epsilon']):.3g}, "
            f"μ scale = {float(g.get('mu_scale', 1.0)):.3g}",
            f"Ω = [{_fmt_vec(g['omega'])}]",
            f"η = [{_fmt_vec(g['eta'])}]"
            + (f", δ = [{_fmt_vec(g['boundary_layer'])}]" if any(g.get("boundary_layer") or ()) else ""),
            f"L = {float(g['differentiator_L']):.4g}, axial damping = {float(g['axial_damping']):.4g} N s/m, "
            f"reference {html.escape(str(g['tension_reference']))}"
            + (f", friction compensation λFC = {float(g['friction_lambda1']):.4g}, "
               f"{float(g['friction_lambda2']):.4g}" if g.get("friction_compensation") else ""),
        ]
        if s.lambda1:
            rows.append(f"adapted Λ1 = [{_fmt_vec(s.lambda1)}]")
            band = mu(s.lambda1, self.sample_time, float(g.get("mu_scale", 1.0)))
            rows.append(f"μ = 4 μ<sub>scale</sub> Λ1 T<sub>e</sub> = [{_fmt_vec(band)}] (derived, (3.34))")
        return '<div style="font-size:0.8em;line-height:1.4">' + "<br>".join(rows) + "</div>"

    def _slider_cb(self, key: str) -> Callable[[Any], None]:
        def cb(event: Any) -> None:
            if event.client is None:  # our own echo of an applied value
                return
            v = float(self.sliders[key].value)  # read once: a worker may show the service's next
            self._shown.record(key, v)
            self._want(lambda g: apply_slider(g, key, v))

        return cb

    def _field_handles(self) -> dict[str, Any]:
        """The gain controls that are not sliders, by their ``GainsModel`` field."""
        return {
            "tension_reference": self.g_reference,
            "drum_inertia": self.g_drum,
            "stretch_compensation": self.g_stretch,
            "friction_feedforward": self.g_friction_ff,
            "friction_compensation": self.g_friction,
        }

    def _field_cb(self, field: str, cast: Callable[[Any], Any]) -> Callable[[Any], None]:
        def cb(event: Any) -> None:
            if event.client is None:
                return
            v = cast(self._field_handles()[field].value)
            self._shown.record(field, v)
            self._want(lambda g: {**g, field: v})

        return cb

    def _want(self, change: Callable[[dict[str, Any]], dict[str, Any]]) -> None:
        if self.view_only:
            self.gains_result.content = "**view-only: gains cannot be changed from this console**"
            if self.applied is not None:
                self._show_gains(self.applied)
            return
        with self._gains_lock:
            base = self.desired or self.applied
            if base is None:
                return
            self.desired = change(base)
        self.commands.submit("gains", self._send_gains)

    def _send_gains(self) -> None:
        """Worker job: send the desired gains if they differ from the applied ones."""
        with self._gains_lock:
            want = self.desired
            if want is None or same_gains(want, self.applied):
                self.desired = None
                return
        try:
            got = self.client.put_gains(want)
        except Exception as exc:  # noqa: BLE001 - shown to the operator, sliders reverted
            with self._gains_lock:
                if self.desired is want:
                    self.desired = None
            self.gains_result.content = f"**{html.escape(describe_error(exc))}**"
            if self.applied is not None:
                self._show_gains(self.applied)
            return
        with self._gains_lock:
            self.applied = got
            done = self.desired is want
            if done:
                self.desired = None
        self.gains_result.content = f"applied at the next cycle boundary ({time.strftime('%H:%M:%S')})"
        if done:
            self._show_gains(got)
