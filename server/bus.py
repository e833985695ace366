"""zenoh publishing of the service: state, events, and the robot file and gains as queryables.

Key expressions (``<robot>`` is the robot's name):

=========================  ==========  ==============================================
``cdpr/<robot>/state``     publisher   :mod:`cdpr.telemetry` state message (JSON, v1) at
                                       the decimated rate, congestion control DROP
``cdpr/<robot>/event``     publisher   one JSON object per event: ``{"v": 1, "kind",
                                       "t", "reason", ...}`` (lifecycle, violations,
                                       trajectories, gains)
``cdpr/<robot>/config``    queryable   the robot file as JSON
``cdpr/<robot>/gains``     queryable   the gains in use as JSON
``cdpr/<robot>/estop``     subscriber  any sample is an e-stop (like ``POST /estop``)
=========================  ==========  ==============================================

Configuration is explicit (:class:`BusConfig`): peer mode, listening on
``tcp/127.0.0.1:<port>``, multicast scouting off, optional ``connect`` endpoints (a
router or another peer).  Publishing happens on the service's publisher thread, never
in the real-time loop (which runs in its own process), and DROP congestion control
means a slow subscriber costs samples, not time.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["BusConfig", "Bus", "EVENT_VERSION"]

EVENT_VERSION = 1


@dataclass(frozen=True)
class BusConfig:
    """zenoh session settings: ``listen`` and ``connect`` endpoint lists
    (``tcp/127.0.0.1:7447`` by default), ``multicast`` scouting (off by default)."""

    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    multicast: bool = False
    mode: str = "peer"

    def zenoh_config(self) -> Any:
        """The ``zenoh.Config`` of these settings."""
        import zenoh

        c = zenoh.Config()
        c.insert_json5("mode", json.dumps(self.mode))
        c.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        c.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        c.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast))
        return c


@dataclass
class Bus:
    """An open zenoh session with the service's publishers and queryables."""

    robot: str
    config: BusConfig = field(default_factory=BusConfig)
    config_json: Callable[[], str] = lambda: "{}"
    gains_json: Callable[[], str] = lambda: "{}"
    on_estop: Callable[[], None] | None = None

    def __post_init__(self) -> None:
        import zenoh

        self.session = zenoh.open(self.config.zenoh_config())
        base = f"cdpr/{self.robot}"
        self.state_key, self.event_key = f"{base}/state", f"{base}/event"
        self._state = self.session.declare_publisher(
            self.state_key, congestion_control=zenoh.CongestionControl.DROP
        )
        self._event = self.session.declare_publisher(self.event_key)
        self._q_config = self.session.declare_queryable(
            f"{base}/config", self._reply(lambda: self.config_json())
        )
        self._q_gains = self.session.declare_queryable(
            f"{base}/gains", self._reply(lambda: self.gains_json())
        )
        self.estop_key = f"{base}/estop"
        cb = self.on_estop
        self._estop = (
            self.session.declare_subscriber(self.estop_key, lambda _sample: cb()) if cb is not None else None
        )

    @staticmethod
    def _reply(payload: Callable[[], str]) -> Callable[[Any], None]:
        def handler(query: Any) -> None:
            query.reply(query.key_expr, payload().encode())

        return handler

    def publish_state(self, payload: bytes) -> None:
        """Put one encoded state message (never blocks: DROP)."""
        self._state.put(payload)

    def publish_event(self, event: dict[str, Any]) -> None:
        """Put one event as versioned JSON."""
        self._event.put(json.dumps({"v": EVENT_VERSION, **event}, default=str).encode())

    def close(self) -> None:
        """Undeclare everything and close the session."""
        for ent in (self._q_config, self._q_gains, self._state, self._event, self._estop):
            if ent is None:
                continue
            try:
                ent.undeclare()
            except Exception:  # noqa: BLE001 - closing anyway
                pass
        self.session.close()
