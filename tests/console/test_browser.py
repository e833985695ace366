"""The console in a real headless Chromium against a real ``cdpr serve`` on loopback.

``cdpr serve`` runs as a subprocess (random ports, a fresh ``CDPR_STATE_DIR`` so the
token is new and printed) and starts the console itself; Playwright drives Debian's
``chromium`` (installed by ``scripts/install-browser.sh``).  The test is skipped -- with
the reason in pytest's summary -- only when no chromium can be installed.

The screenshot of the 3D view is kept as a test artefact in ``$CDPR_TEST_ARTIFACTS``
(default: pytest's temporary directory; the path is printed).
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

MAIN = Path(__file__).resolve().parents[2]
RATE = "200"  # Hz of wall pacing: the loop leaves the browser CPU (the sim runs at 1 ms per cycle)
VIEW = (1280, 800)  # browser viewport, px: software WebGL costs per pixel


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _chromium() -> str | None:
    for c in (os.environ.get("CDPR_CHROMIUM"), shutil.which("chromium"), "/usr/bin/chromium"):
        if c and os.access(c, os.X_OK):
            return c
    return None


@pytest.fixture(scope="module")
def chromium() -> str:
    """Path of the chromium binary; installs it with the project's script when missing,
    skips (loudly, with the script's reason) only when that fails."""
    path = _chromium()
    if path is None:
        r = subprocess.run(
            ["bash", str(MAIN / "scripts" / "install-browser.sh")],
            capture_output=True,
            text=True,
            timeout=900,
        )
        path = _chromium()
        if path is None:
            reason = (r.stderr or r.stdout).strip().replace("\n", " | ") or "no reason given"
            pytest.skip(f"BROWSER TEST NOT RUN: chromium could not be installed: {reason}")
    return path


@dataclass
class Served:
    """A running ``cdpr serve`` and what it printed."""

    proc: subprocess.Popen[str]
    rest: str
    console: str
    token: str
    zport: int
    tmp: Path
    lines: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.http = httpx.Client(base_url=self.rest, timeout=10.0)
        self.auth = {"Authorization": f"Bearer {self.token}"}

    def state(self) -> dict[str, Any]:
        r = self.http.get("/state")
        assert r.status_code == 200, r.text
        return dict(r.json())

    def wait(self, pred: Any, timeout: float = 20.0, what: str = "condition") -> dict[str, Any]:
        t_end = time.monotonic() + timeout
        s: dict[str, Any] = {}
        while time.monotonic() < t_end:
            s = self.state()
            if pred(s):
                return s
            time.sleep(0.05)
        raise AssertionError(f"{what} not reached in {timeout} s; last state {s}")


def _stop(proc: subprocess.Popen[str], sig: int = signal.SIGINT) -> None:
    """Stop a process this test started (its own session): ``sig``, then SIGKILL to
    its process group after 8 s."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(8)
        except subprocess.TimeoutExpired:
            pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # what is left of the group it leads
    except (ProcessLookupError, PermissionError):
        pass
    proc.wait(10)


def _read_until(proc: subprocess.Popen[str], pattern: str, timeout: float, lines: list[str]) -> re.Match[str]:
    assert proc.stdout is not None
    t_end = time.monotonic() + timeout
    rx = re.compile(pattern)
    while time.monotonic() < t_end:
        line = proc.stdout.readline()
        if line == "" and proc.poll() is not None:
            break
        lines.append(line)
        m = rx.search(line)
        if m:
            return m
    raise AssertionError(f"no line matching {pattern!r} in {timeout} s; got {lines}")


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    tmp = tmp_path_factory.mktemp("console-serve")
    zport = _free_port()
    env = {**os.environ, "CDPR_STATE_DIR": str(tmp / "state"), "CDPR_CACHE_DIR": str(tmp / "cache")}
    env.pop("CDPR_TOKEN", None)
    cmd = [sys.executable, "-m", "server.cli", "serve", "--port", "0", "--zenoh-port", str(zport)]
    cmd += ["--console-port", "0", "--rate", RATE, "--state-rate", "50"]
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        cwd=MAIN,
        start_new_session=True,
    )
    lines: list[str] = []
    try:
        rest = _read_until(proc, r"^REST: (http://\S+)", 120, lines).group(1)
        console = _read_until(proc, r"^Console: (http://\S+)", 30, lines).group(1)
        token = _read_until(proc, r"^Token: (\S+)  \(stored", 30, lines).group(1)
        s = Served(proc, rest, console, token, zport, tmp, lines)
        s.wait(lambda st: st["lifecycle"] == "active", 150, "an active loop")  # cold numba caches: slow
        yield s
    finally:
        _stop(proc)


@pytest.fixture(scope="module")
def browser(chromium: str) -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=chromium,
            headless=True,
            # software compositing: compositing through SwiftShader's GL left the page at about
            # 1 frame/s here (WebGL still runs on SwiftShader), and Playwright's click waits for
            # animation frames, so clicks timed out now and then; with it, about 13 frames/s
            args=[
                "--no-sandbox",
                "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader",
                "--disable-gpu-compositing",
            ],
        )
        try:
            yield b
        finally:
            b.close()


@dataclass
class Page:
    page: Any
    errors: list[str]


def _open(browser: Any, url: str) -> Page:
    page = browser.new_page(viewport={"width": VIEW[0], "height": VIEW[1]})
    errors: list[str] = []
    page.on("console", lambda m: errors.append(f"console.{m.type}: {m.text}") if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(f"pageerror: {e}"))
    page.goto(url + "?fixedDpr=0.5")  # viser's render-resolution setting: software WebGL costs per pixel
    page.get_by_role("button", name="E-STOP").wait_for(timeout=30_000)
    page.get_by_text("lifecycle", exact=True).wait_for(timeout=30_000)  # the first state arrived
    return Page(page, errors)


def _slider(page: Any, label: str) -> Any:
    """The thumb of the slider labelled ``label``."""
    row = page.locator("label", has_text=re.compile(f"^{re.escape(label)}$")).first.locator(
        "xpath=ancestor::div[contains(@class,'mantine-Flex-root')][.//*[@role='slider']][1]"
    )
    return row.locator("[role=slider]").first


def _poll(fn: Any, timeout: float = 10.0) -> Any:
    t_end = time.monotonic() + timeout
    v = fn()
    while not v and time.monotonic() < t_end:
        time.sleep(0.1)
        v = fn()
    return v


_TAB_DIAG = """async (name) => {
  const el = [...document.querySelectorAll('[role=tab]')].find(e => (e.textContent || '').trim() === name);
  if (!el) return {found: false};
  const frame = () => new Promise(r => requestAnimationFrame(t => r(t)));
  const out = {found: true, visibility: document.visibilityState, hasFocus: document.hasFocus(), rects: []};
  const t0 = performance.now();
  for (let i = 0; i < 6; i++) {
    const t = await Promise.race([frame(), new Promise(r => setTimeout(() => r(-1), 2000))]);
    const b = el.getBoundingClientRect();
    out.rects.push([Math.round(performance.now() - t0), t, b.x, b.y, b.width, b.height]);
  }
  const cs = getComputedStyle(el);
  out.style = [cs.visibility, cs.display, cs.opacity, cs.pointerEvents];
  out.animations = document.getAnimations().length;
  return out;
}"""


def _tab(page: Any, name: str) -> None:
    """Click the tab ``name``; when Playwright's wait for a visible, stable element times out,
    print where the tab was over six animation frames and how far apart they came, then fail."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    try:
        page.get_by_role("tab", name=name).click(timeout=30_000)
    except PlaywrightTimeout:
        diag = page.evaluate(_TAB_DIAG, name)
        print(f"TAB-DIAG {name}: {diag}", flush=True)
        raise


def _non_blank(png: bytes, box: dict[str, float]) -> tuple[int, float]:
    """Distinct colours in the region ``box`` (px) of the screenshot ``png``, and the
    share of its pixels that differ from the most common colour (the background)."""
    import io

    from PIL import Image

    im = Image.open(io.BytesIO(png)).convert("RGB")
    x0, y0 = int(box["x"]), int(box["y"])
    region = np.asarray(im.crop((x0, y0, x0 + int(box["width"]), y0 + int(box["height"])))).reshape(-1, 3)
    cols, counts = np.unique(region, axis=0, return_counts=True)
    return len(cols), 1.0 - counts.max() / counts.sum()


@pytest.fixture(scope="module")
def operator(served: Served, browser: Any) -> Iterator[Page]:
    """One page on the console ``cdpr serve`` started (with the token), shared by the
    tests below in order: opening a page costs seconds of software rendering."""
    pg = _open(browser, served.console)
    try:
        yield pg
    finally:
        if not pg.page.is_closed():
            pg.page.close()


def test_page_loads_renders_the_scene_and_shows_the_panels(
    served: Served, operator: Page, tmp_path_factory: pytest.TempPathFactory
) -> None:
    page = operator.page
    page.get_by_text("ACTIVE", exact=True).wait_for(timeout=20_000)
    time.sleep(1.0)  # let the scene, the labels and a few plot updates arrive
    canvases = page.locator("canvas")
    boxes = [canvases.nth(i).bounding_box() for i in range(canvases.count())]
    box = max((b for b in boxes if b), key=lambda b: b["width"] * b["height"])  # the 3D view
    assert box["width"] > 400 and box["height"] > 400, box
    png = page.screenshot()
    art = Path(os.environ.get("CDPR_TEST_ARTIFACTS") or tmp_path_factory.mktemp("artifacts"))
    art.mkdir(parents=True, exist_ok=True)
    (art / "console-page.png").write_bytes(png)
    print(f"screenshot: {art / 'console-page.png'}")
    n_colours, drawn = _non_blank(png, box)
    assert n_colours > 100 and drawn > 0.05, (n_colours, drawn)
    # the panels
    for text in ("Operate", "Tune", "View", "Events", "Plots"):
        assert page.get_by_role("tab", name=text).count() == 1, text
    for text in ("tracking error", "adapted gain", "cable tensions [N]", "service", "trajectory"):
        assert page.get_by_text(text).count() >= 1, text
    for name in ("Activate", "Deactivate", "Reset fault", "Start", "Stop (hold)"):
        assert page.get_by_role("button", name=name, exact=True).is_enabled(), name
    # the e-stop stays in view whatever tab is open
    for tab in ("Tune", "Events", "Operate"):
        _tab(page, tab)
        b = page.get_by_role("button", name="E-STOP").bounding_box()
        assert b is not None and 0 <= b["y"] and b["y"] + b["height"] <= VIEW[1], (tab, b)
    assert operator.errors == [], operator.errors


def test_moving_a_gain_slider_changes_the_gain_the_service_reports(served: Served, operator: Page) -> None:
    page = operator.page
    g0 = served.http.get("/gains").json()
    try:
        _tab(page, "Tune")
        thumb = _slider(page, "Λ trans")
        assert _poll(lambda: thumb.get_attribute("aria-disabled") == "false")
        assert float(thumb.get_attribute("aria-valuenow")) == pytest.approx(g0["lam"][0])
        thumb.focus()
        page.keyboard.press("ArrowRight")
        page.keyboard.press("ArrowRight")  # step 0.5 1/s
        want = g0["lam"][0] + 1.0

        def applied() -> bool:
            return bool(np.allclose(served.http.get("/gains").json()["lam"][:3], want))

        assert _poll(applied, 10), served.http.get("/gains").json()
        g1 = served.http.get("/gains").json()
        assert g1["lam"][3:] == g0["lam"][3:]  # only the translation group moved
        assert {k: v for k, v in g1.items() if k != "lam"} == {k: v for k, v in g0.items() if k != "lam"}
        # the applied value is echoed back in the page
        assert _poll(
            lambda: page.get_by_text(re.compile(rf"Λ = \[{want:g}, {want:g}, {want:g},")).count() >= 1
        )
        assert page.get_by_text("applied at the next cycle boundary", exact=False).count() == 1
        assert operator.errors == [], operator.errors
    finally:
        _tab(page, "Operate")
        served.http.put("/gains", json=g0, headers=served.auth)


def test_the_gain_checkboxes_change_what_the_service_applies(served: Served, operator: Page) -> None:
    """Each switch of the Tune tab that the service accepts here turns its field on, and off
    again (the friction-compensation box raised in its callback before and did nothing)."""
    page = operator.page
    g0 = served.http.get("/gains").json()
    try:
        _tab(page, "Tune")
        for label, key in (
            ("drum inertia feed-forward", "drum_inertia"),
            ("stretch compensation", "stretch_compensation"),
            ("friction compensation", "friction_compensation"),
        ):
            box = page.get_by_role("checkbox", name=label, exact=True)
            assert _poll(lambda box=box: box.is_enabled()), label
            before = bool(served.http.get("/gains").json()[key])
            assert box.is_checked() == before, label
            for want in (not before, before):
                box.click()
                on = _poll(lambda k=key, w=want: served.http.get("/gains").json()[k] == w, 10)
                assert on, (label, want)
        assert operator.errors == [], operator.errors
    finally:
        _tab(page, "Operate")
        served.http.put("/gains", json=g0, headers=served.auth)


def test_estop_in_the_page_stops_the_robot_and_the_page_can_reset_it(served: Served, operator: Page) -> None:
    page = operator.page
    served.wait(lambda s: s["lifecycle"] == "active")
    since = max((e["seq"] for e in served.http.get("/events").json()), default=0)
    page.get_by_role("button", name="E-STOP").click()
    served.wait(lambda s: s["lifecycle"] == "fault", 5, "the e-stop fault")
    evs = served.http.get("/events", params={"since": since}).json()
    assert any(e["kind"] == "fault" and e.get("check") == "estop" for e in evs), evs
    page.get_by_text("FAULT", exact=True).wait_for(timeout=10_000)
    _tab(page, "Events")
    page.get_by_text("check=estop").first.wait_for(timeout=10_000)  # the fault, in the event log
    _tab(page, "Operate")
    # the robot stays stopped; the page's own buttons bring it back
    time.sleep(0.5)
    assert served.state()["lifecycle"] == "fault"
    page.get_by_role("button", name="Reset fault", exact=True).click()
    served.wait(lambda s: s["lifecycle"] == "inactive", 10, "the reset")
    page.get_by_role("button", name="Activate", exact=True).click()
    served.wait(lambda s: s["lifecycle"] == "active", 10, "the activation")
    assert operator.errors == [], operator.errors


@pytest.fixture()
def view_only(served: Served) -> Iterator[str]:
    """A second console, started as ``cdpr console`` without a token."""
    env = {k: v for k, v in os.environ.items() if k != "CDPR_TOKEN"}
    env["CDPR_CACHE_DIR"] = str(served.tmp / "cache")
    cmd = [
        sys.executable,
        "-m",
        "server.cli",
        "console",
        "--api",
        served.rest,
        "--connect",
        f"tcp/127.0.0.1:{served.zport}",
        "--port",
        "0",
        "--token-file",
        str(served.tmp / "no-such-token"),
    ]
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        cwd=MAIN,
        start_new_session=True,
    )
    lines: list[str] = []
    try:
        url = _read_until(proc, r"^Console: (http://\S+)", 60, lines).group(1)
        _read_until(proc, r"^Console: view-only: no token", 30, lines)
        yield url
    finally:
        _stop(proc, signal.SIGTERM)
    assert proc.returncode == 0, lines  # a clean exit on SIGTERM


def test_view_only_console_says_so_and_changes_nothing(
    served: Served, browser: Any, operator: Page, view_only: str
) -> None:
    operator.page.close()  # one page at a time: software WebGL shares the test machine's two cores
    pg = _open(browser, view_only)
    page = pg.page
    try:
        g0 = served.http.get("/gains").json()
        served.wait(lambda s: s["lifecycle"] == "active")
        since = max((e["seq"] for e in served.http.get("/events").json()), default=0)
        page.get_by_text("View-only").first.wait_for(timeout=10_000)
        page.get_by_text("VIEW-ONLY", exact=True).wait_for(timeout=10_000)
        for name in ("Activate", "Deactivate", "Reset fault", "Start", "Stop (hold)"):
            assert page.get_by_role("button", name=name, exact=True).is_disabled(), name
        assert page.get_by_role("button", name="E-STOP").is_enabled()  # the service takes it from anyone
        _tab(page, "Tune")
        thumb = _slider(page, "Λ trans")
        assert _poll(lambda: float(thumb.get_attribute("aria-valuenow") or "nan") == g0["lam"][0])
        assert thumb.get_attribute("aria-disabled") == "true"
        # the number box beside the slider is not disabled by viser: typing in it must not change the gain
        box = thumb.locator("xpath=ancestor::div[contains(@class,'mantine-Flex-root')][1]//input[@inputmode]")
        box.first.fill(str(g0["lam"][0] + 5.0))
        box.first.press("Enter")
        page.get_by_text("view-only: gains cannot be changed").wait_for(timeout=10_000)
        time.sleep(1.5)
        assert served.http.get("/gains").json() == g0
        assert served.state()["lifecycle"] == "active"
        evs = served.http.get("/events", params={"since": since}).json()
        assert not [e for e in evs if e["kind"] in ("gains", "lifecycle", "mode", "trajectory")], evs
        # and the slider was put back to the applied value
        assert _poll(lambda: float(thumb.get_attribute("aria-valuenow")) == g0["lam"][0])
        # the workspace surface the first console computed is this one's too: from the cache
        _tab(page, "View")
        assert _poll(lambda: page.get_by_text(re.compile(r"workspace surface: [0-9.]+ m³")).count() == 1, 30)
        assert page.get_by_text("from the cache", exact=False).count() == 1
        assert pg.errors == [], pg.errors
    finally:
        page.close()
