"""The console's side of the service's REST API (``server/api.py``), over plain HTTP.

:class:`ServiceClient` is the only way the console changes anything: every mutating
request carries the bearer token, and a client without one refuses mutating calls
itself (:class:`ViewOnlyError`) before anything goes on the wire -- the service would
refuse them too (401).  ``POST /estop`` is the exception, as on the service: anyone who
can reach the service may stop the robot.

Errors are typed and subclass the builtins:

* :class:`ServiceUnreachable` (``ConnectionError``): no service answers at the URL;
* :class:`RequestRefused` (``ValueError``): the service answered 4xx/5xx; ``status`` is
  the HTTP status and ``detail`` the service's reason (for 422 the first offending key
  or sample, as the service words it);
* :class:`ViewOnlyError` (``PermissionError``): no token, or the service refused it.

Units are the service's: SI, angles in radians.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import httpx

__all__ = [
    "ServiceClient",
    "CommandQueue",
    "ServiceUnreachable",
    "RequestRefused",
    "ViewOnlyError",
    "default_token_path",
    "load_token",
]


class ServiceUnreachable(ConnectionError):
    """No cdpr service answers at the REST URL."""


class RequestRefused(ValueError):
    """The service answered with an error status; ``detail`` is its reason."""

    def __init__(self, status: int, detail: str) -> None:
        super().__init__(f"HTTP {status}: {detail}")
        self.status = status
        self.detail = detail


class ViewOnlyError(PermissionError):
    """A mutating request from a console without a (valid) token."""


def default_token_path() -> Path:
    """Where ``cdpr serve`` stores its token: ``$CDPR_STATE_DIR/token`` or
    ``~/.config/cdpr/token`` (the same rule as the service, restated here because the
    console never imports the server)."""
    return Path(os.environ.get("CDPR_STATE_DIR", Path.home() / ".config" / "cdpr")) / "token"


def load_token(path: str | Path | None = None, env: Mapping[str, str] | None = None) -> str | None:
    """The bearer token: ``$CDPR_TOKEN`` if set, else the first line of ``path`` (default
    :func:`default_token_path`); ``None`` when neither exists or the file is unreadable."""
    env = os.environ if env is None else env
    tok = env.get("CDPR_TOKEN", "").strip()
    if tok:
        return tok
    p = Path(path) if path is not None else default_token_path()
    try:
        tok = p.read_text().strip()
    except OSError:
        return None
    return tok or None


def _detail(resp: httpx.Response) -> str:
    """The service's ``detail`` of an error response, flattened to one line."""
    try:
        body = resp.json()
    except ValueError:
        return resp.text.strip() or resp.reason_phrase
    det = body.get("detail", body) if isinstance(body, dict) else body
    if isinstance(det, list):  # FastAPI validation errors: [{"loc": [...], "msg": ...}]
        parts = []
        for e in det:
            if isinstance(e, dict):
                loc = ".".join(str(x) for x in e.get("loc", ()) if x != "body")
                parts.append(f"{loc}: {e.get('msg', e)}" if loc else str(e.get("msg", e)))
            else:
                parts.append(str(e))
        return "; ".join(parts)
    return str(det)


class ServiceClient:
    """REST client of one cdpr service.

    Parameters
    ----------
    api : base URL of the service, e.g. ``http://127.0.0.1:8000``
    token : bearer token of the mutating endpoints; ``None``: view-only
    timeout : seconds per request
    """

    def __init__(self, api: str, token: str | None = None, *, timeout: float = 5.0) -> None:
        self.api = api.rstrip("/")
        self.token = token
        self._http = httpx.Client(base_url=self.api, timeout=timeout)

    # -- plumbing -------------------------------------------------------------------------
    @property
    def can_operate(self) -> bool:
        """True when the client holds a token (mutating requests are allowed)."""
        return self.token is not None

    def close(self) -> None:
        """Close the HTTP connection pool."""
        self._http.close()

    def _request(self, method: str, path: str, *, auth: bool = False, **kw: Any) -> Any:
        if auth and self.token is None:
            raise ViewOnlyError(f"view-only console: {method} {path} needs the service's token")
        headers = {"Authorization": f"Bearer {self.token}"} if auth else None
        try:
            resp = self._http.request(method, path, headers=headers, **kw)
        except httpx.TransportError as exc:
            raise ServiceUnreachable(
                f"no cdpr service at {self.api} ({exc.__class__.__name__}: {exc})"
            ) from exc
        if resp.status_code == 401:
            raise ViewOnlyError(f"the service refused the token: {_detail(resp)}")
        if resp.status_code >= 400:
            raise RequestRefused(resp.status_code, _detail(resp))
        return resp.json() if resp.content else None

    def wait_until_reachable(self, timeout: float) -> dict[str, Any]:
        """The robot file (``GET /robot``), retrying until ``timeout`` seconds have passed;
        :class:`ServiceUnreachable` (with the last reason) if the service never answers."""
        t_end = time.monotonic() + max(0.0, timeout)
        while True:
            try:
                robot = self._request("GET", "/robot")
            except (ServiceUnreachable, RequestRefused) as exc:
                if time.monotonic() >= t_end:
                    if isinstance(exc, RequestRefused):
                        raise ServiceUnreachable(f"{self.api} is not a cdpr service: {exc}") from exc
                    raise
                time.sleep(0.2)
                continue
            if not isinstance(robot, dict) or "anchors" not in robot:
                raise ServiceUnreachable(f"{self.api}/robot did not return a robot file")
            return robot

    def check_token(self) -> bool:
        """Whether the service accepts the token, without changing anything.

        Sends ``PUT /mode`` with an empty body: the service checks the token first (401
        if wrong) and then refuses the empty change with 422, so a 422 proves the token
        and moves nothing.  ``False`` without a token."""
        if self.token is None:
            return False
        try:
            self._request("PUT", "/mode", auth=True, json={})
        except ViewOnlyError:
            return False
        except RequestRefused as exc:
            return exc.status == 422
        return True

    # -- reads ----------------------------------------------------------------------------
    def robot(self) -> dict[str, Any]:
        """The robot file in use (``GET /robot``)."""
        return dict(self._request("GET", "/robot"))

    def state(self) -> dict[str, Any]:
        """The latest state message (``GET /state``, :mod:`cdpr.telemetry` v1)."""
        return dict(self._request("GET", "/state"))

    def gains(self) -> dict[str, Any]:
        """The gains in use (``GET /gains``)."""
        return dict(self._request("GET", "/gains"))

    def trajectories(self) -> list[dict[str, Any]]:
        """The stored trajectories (``GET /trajectories``)."""
        return list(self._request("GET", "/trajectories"))

    def events(self, since: int = 0) -> list[dict[str, Any]]:
        """Events with ``seq > since``, oldest first (``GET /events``)."""
        return list(self._request("GET", "/events", params={"since": since}))

    # -- commands -------------------------------------------------------------------------
    def put_gains(self, gains: Mapping[str, Any]) -> dict[str, Any]:
        """Set the gains (``PUT /gains``); returns the values the service applied."""
        return dict(self._request("PUT", "/gains", auth=True, json=dict(gains)))

    def put_mode(self, lifecycle: str | None = None, output: str | None = None) -> str:
        """Change lifecycle (``active``/``inactive``/``reset``) and/or output mode."""
        body = {k: v for k, v in (("lifecycle", lifecycle), ("output", output)) if v is not None}
        return str(self._request("PUT", "/mode", auth=True, json=body)["detail"])

    def post_trajectory(self, request: Mapping[str, Any]) -> dict[str, Any]:
        """Upload a trajectory (``POST /trajectories``); the service validates it against
        the workspace and the limits and returns its id, or refuses it (422)."""
        return dict(self._request("POST", "/trajectories", auth=True, json=dict(request)))

    def start_trajectory(self, tid: int) -> str:
        """Start stored trajectory ``tid`` at the next cycle."""
        return str(self._request("POST", f"/trajectories/{int(tid)}/start", auth=True)["detail"])

    def stop(self) -> str:
        """Drop the running trajectory and hold the present pose."""
        return str(self._request("POST", "/stop", auth=True)["detail"])

    def estop(self) -> str:
        """E-stop (no token needed): drives deactivated within two cycles."""
        return str(self._request("POST", "/estop")["detail"])


class CommandQueue:
    """REST requests off the GUI's threads: one worker runs the jobs in order.

    A job is submitted under a ``key``; a job still waiting is *replaced* by a newer one
    with the same key (a slider dragged through twenty values sends one ``PUT /gains``
    with the last).  Exceptions of a job go to ``on_error(key, exc)``.
    """

    def __init__(self, on_error: Callable[[str, BaseException], None]) -> None:
        self.on_error = on_error
        self._jobs: dict[str, Callable[[], None]] = {}
        self._order: list[str] = []
        self._cv = threading.Condition()
        self._closed = False
        self._busy: str | None = None
        self._thread = threading.Thread(target=self._run, name="console-commands", daemon=True)
        self._thread.start()

    def submit(self, key: str, job: Callable[[], None]) -> None:
        """Queue ``job`` under ``key`` (replacing a waiting job of the same key)."""
        with self._cv:
            if key not in self._jobs:
                self._order.append(key)
            self._jobs[key] = job
            self._cv.notify()

    def pending(self, key: str) -> bool:
        """Whether a job of ``key`` is waiting or running."""
        with self._cv:
            return key in self._jobs or self._busy == key

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Block until no job waits or runs (tests); whether that happened in time."""
        t_end = time.monotonic() + timeout
        with self._cv:
            while self._jobs or self._busy is not None:
                left = t_end - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(left)
        return True

    def close(self) -> None:
        """Stop the worker after the running job."""
        with self._cv:
            self._closed = True
            self._jobs.clear()
            self._order.clear()
            self._cv.notify_all()
        self._thread.join(5.0)

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._order and not self._closed:
                    self._cv.wait()
                if self._closed:
                    return
                key = self._order.pop(0)
                job = self._jobs.pop(key)
                self._busy = key
            try:
                job()
            except Exception as exc:  # noqa: BLE001 - reported to the GUI, the worker goes on
                self.on_error(key, exc)
            finally:
                with self._cv:
                    self._busy = None
                    self._cv.notify_all()
