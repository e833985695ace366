"""Live state and events from the service: zenoh first, REST as the fallback.

:class:`StateFeed` subscribes to ``cdpr/<robot>/state`` and ``cdpr/<robot>/event``
(:mod:`server.bus`; the console connects to the service's zenoh endpoint, or to a
router, as a peer that does not listen itself).  The zenoh callbacks only store the
newest payload and its arrival time -- decoding happens when the console's render loop
asks for it (:meth:`StateFeed.latest`), so a 100 Hz publication costs the console one
decode per rendered frame, not per sample, and the service never waits for the console
(its publisher drops samples under congestion).

When zenoh delivers nothing for ``stale_after`` seconds (no zenoh, a wrong endpoint, a
firewall), a poller thread reads ``GET /state`` at ``poll_hz`` instead, and
:attr:`StateFeed.source` says so.  Events come from zenoh as they happen and, as a
backstop, from ``GET /events?since=N`` every ``events_every`` seconds; they are
de-duplicated by their ``seq`` and handed out oldest first.
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from cdpr.telemetry import StateMessage, decode
from console.client import RequestRefused, ServiceClient, ServiceUnreachable, ViewOnlyError

__all__ = ["StateFeed", "FeedStatus", "zenoh_config"]


def zenoh_config(connect: Sequence[str]) -> Any:
    """A ``zenoh.Config`` for the console: peer mode, connecting to ``connect`` (the
    service's endpoint or a router, e.g. ``tcp/127.0.0.1:7447``), listening nowhere,
    multicast scouting off."""
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    c.insert_json5("listen/endpoints", "[]")
    c.insert_json5("scouting/multicast/enabled", "false")
    return c


@dataclass(frozen=True)
class FeedStatus:
    """Where the state comes from now.

    Attributes
    ----------
    source : ``"zenoh"``, ``"REST"`` (polling) or ``"none"`` (nothing received yet)
    age_s : seconds since the newest state arrived (``inf`` before the first)
    zenoh_hz : rate of the zenoh state samples over the last second, Hz
    rest_ok : whether the last REST request succeeded
    """

    source: str
    age_s: float
    zenoh_hz: float
    rest_ok: bool


class StateFeed:
    """Newest state message and new events of one robot's service.

    Parameters
    ----------
    robot : the robot's name (the ``<robot>`` of the key expressions)
    client : REST client of the same service (fallback and event history)
    connect : zenoh endpoints to connect to; empty: REST only
    stale_after : seconds without a zenoh sample before REST polling takes over
    poll_hz : rate of the REST fallback, Hz
    events_every : period of the REST event backstop, s
    """

    def __init__(
        self,
        robot: str,
        client: ServiceClient,
        connect: Sequence[str] = (),
        *,
        stale_after: float = 1.0,
        poll_hz: float = 20.0,
        events_every: float = 2.0,
    ) -> None:
        self.robot = robot
        self.client = client
        self.connect = tuple(connect)
        self.stale_after = stale_after
        self.poll_period = 1.0 / poll_hz
        self.events_every = events_every
        # newest raw state of each source: (arrival number, payload, monotonic arrival time)
        self._zenoh_raw: tuple[int, bytes, float] | None = None
        self._rest_state: tuple[int, bytes, float] | None = None
        self._arrival_no = 0
        self._decoded: tuple[tuple[str, int], StateMessage] | None = None  # (which raw, message)
        self._arrivals: deque[float] = deque(maxlen=400)
        self._events: deque[dict[str, Any]] = deque(maxlen=2000)
        self._seen: set[int] = set()
        self._seen_order: deque[int] = deque()
        self._last_event_seq = 0
        self._rest_ok = True
        self._stop = threading.Event()
        self._session: Any = None
        self._subs: list[Any] = []
        self._thread: threading.Thread | None = None
        self.zenoh_error: str | None = None

    # -- life -----------------------------------------------------------------------------
    def start(self) -> None:
        """Open the zenoh session (if endpoints are given), fetch the event history, start
        the REST poller thread.  A zenoh failure is kept in :attr:`zenoh_error`, not raised:
        the console then runs on REST."""
        if self.connect:
            try:
                import zenoh

                self._session = zenoh.open(zenoh_config(self.connect))
                base = f"cdpr/{self.robot}"
                self._subs = [
                    self._session.declare_subscriber(f"{base}/state", self._on_state),
                    self._session.declare_subscriber(f"{base}/event", self._on_event),
                ]
            except Exception as exc:  # noqa: BLE001 - zenoh raises its own ZError; reported, REST takes over
                self.zenoh_error = f"zenoh at {', '.join(self.connect)}: {exc}"
                self._session = None
        try:
            self._add_events(self.client.events(0)[-100:])
        except (ServiceUnreachable, RequestRefused, ViewOnlyError):
            self._rest_ok = False
        self._thread = threading.Thread(target=self._poll, name="console-feed", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the poller and close the zenoh session."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # noqa: BLE001 - closing anyway
                pass
        if self._session is not None:
            self._session.close()
            self._session = None

    # -- zenoh callbacks (zenoh's threads: store and return) ------------------------------
    def _on_state(self, sample: Any) -> None:
        now = time.monotonic()
        self._arrival_no += 1
        self._zenoh_raw = (self._arrival_no, sample.payload.to_bytes(), now)
        self._arrivals.append(now)

    def _on_event(self, sample: Any) -> None:
        try:
            ev = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        if isinstance(ev, dict):
            self._events.append(ev)

    # -- REST poller ----------------------------------------------------------------------
    def _zenoh_fresh(self, now: float) -> bool:
        raw = self._zenoh_raw
        return raw is not None and now - raw[2] <= self.stale_after

    def _poll(self) -> None:
        next_events = time.monotonic() + self.events_every
        while not self._stop.wait(self.poll_period):
            now = time.monotonic()
            if not self._zenoh_fresh(now):
                try:
                    payload = json.dumps(self.client.state()).encode()
                    self._arrival_no += 1
                    self._rest_state = (self._arrival_no, payload, time.monotonic())
                    self._rest_ok = True
                except RequestRefused:  # 503: no state yet
                    self._rest_ok = True
                except (ServiceUnreachable, ViewOnlyError):
                    self._rest_ok = False
            if now >= next_events:
                next_events = now + self.events_every
                try:
                    self._add_events(self.client.events(self._last_event_seq))
                    self._rest_ok = True
                except (ServiceUnreachable, RequestRefused, ViewOnlyError):
                    self._rest_ok = False

    def _add_events(self, evs: list[dict[str, Any]]) -> None:
        for ev in evs:
            self._events.append(ev)

    # -- what the render loop reads -------------------------------------------------------
    def latest(self) -> StateMessage | None:
        """The newest state message from either source (``None`` before the first);
        decoded once per new arrival."""
        cands = [(r[2], name, r) for name, r in (("zenoh", self._zenoh_raw), ("REST", self._rest_state)) if r]
        if not cands:
            return None
        _, name, raw = max(cands, key=lambda c: c[0])
        key = (name, raw[0])
        if self._decoded is None or self._decoded[0] != key:
            try:
                self._decoded = (key, decode(raw[1]))
            except ValueError:  # a newer encoding or garbage: keep showing the last good one
                return self._decoded[1] if self._decoded else None
        return self._decoded[1]

    def status(self) -> FeedStatus:
        """Source and freshness of the state now."""
        now = time.monotonic()
        raw, rest = self._zenoh_raw, self._rest_state
        times = [(raw[2], "zenoh")] if raw is not None else []
        if rest is not None:
            times.append((rest[2], "REST"))
        if not times:
            return FeedStatus("none", float("inf"), 0.0, self._rest_ok)
        t_new, src = max(times)
        if self._zenoh_fresh(now):
            src = "zenoh"
        n = sum(1 for t in list(self._arrivals) if now - t <= 1.0)
        return FeedStatus(src, now - t_new, float(n), self._rest_ok)

    def take_events(self) -> list[dict[str, Any]]:
        """Events not handed out before, oldest first (by ``seq``)."""
        out = []
        while self._events:
            ev = self._events.popleft()
            seq = ev.get("seq")
            if not isinstance(seq, int) or seq in self._seen:
                continue
            self._seen.add(seq)
            self._seen_order.append(seq)
            if len(self._seen_order) > 10000:
                self._seen.discard(self._seen_order.popleft())
            self._last_event_seq = max(self._last_event_seq, seq)
            out.append(ev)
        out.sort(key=lambda e: e["seq"])
        return out
