"""The state message the service publishes (zenoh ``cdpr/<robot>/state``, REST ``/state``,
the websocket), encoding version 1.

One UTF-8 JSON object per message, so any language reads it::

    {"v": 1, "robot": "micarosi", "seq": 1234, "t": 1.234,            # s since start
     "lifecycle": "active", "mode": "torque", "status": "ok",
     "pose": [x, y, z, roll, pitch, yaw],        # m, rad: the controller's estimate
     "rate": [vx, vy, vz, droll, dpitch, dyaw],  # m/s, rad/s (Euler-angle rates)
     "reference": [...6],                        # m, rad
     "tensions": [...m],                         # N, commanded
     "lengths": [...m],                          # m, measured
     "pos_error": e_p, "orient_error": e_o,      # m, rad: |reference - pose|
     "lambda1": [...6],                          # adapted ASTSMC gain
     "trajectory": "id" | null, "progress": 0..1,
     "lateness_us": ..., "compute_us": ..., "overruns": n}

Readers must ignore keys they do not know (later minor additions) and refuse a larger
``v`` (:func:`decode` does both).  Lives in ``cdpr`` so the console, which talks to the
service only over zenoh and REST, decodes it without importing the server.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any

__all__ = ["VERSION", "StateMessage", "encode", "decode"]

VERSION = 1


@dataclass
class StateMessage:
    """One published state; see the module docstring for the fields and units."""

    robot: str
    seq: int
    t: float
    lifecycle: str
    mode: str
    status: str
    pose: list[float]
    rate: list[float]
    reference: list[float]
    tensions: list[float]
    lengths: list[float]
    pos_error: float
    orient_error: float
    lambda1: list[float] = field(default_factory=list)
    trajectory: str | None = None
    progress: float = 0.0
    lateness_us: float = 0.0
    compute_us: float = 0.0
    overruns: int = 0
    v: int = VERSION

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (non-finite numbers become ``null``)."""
        return _finite(asdict(self))


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    return obj


def encode(msg: StateMessage) -> bytes:
    """UTF-8 JSON of ``msg``."""
    return json.dumps(msg.to_dict(), separators=(",", ":")).encode()


def decode(payload: bytes | str) -> StateMessage:
    """The message in ``payload``; ``ValueError`` for another format or a newer version."""
    try:
        d = json.loads(payload)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"state message: not JSON ({exc})") from exc
    if not isinstance(d, dict) or "v" not in d:
        raise ValueError("state message: no version field 'v'")
    if int(d["v"]) > VERSION:
        raise ValueError(f"state message: version {d['v']} is newer than this reader's {VERSION}")
    known = {f for f in StateMessage.__dataclass_fields__}
    kw = {k: v for k, v in d.items() if k in known}
    for k in ("pos_error", "orient_error", "progress", "lateness_us", "compute_us"):
        if kw.get(k) is None and k in kw:
            kw[k] = math.nan
    try:
        return StateMessage(**kw)
    except TypeError as exc:
        raise ValueError(f"state message: {exc}") from exc
