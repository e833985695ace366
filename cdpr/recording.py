"""The run recording format (version 1): one columnar table per run, Parquet via pyarrow.

A *recording* holds, per control cycle, what went to the drives and what came back, plus
the service's view (estimated pose, reference, commanded tensions) when the service made
it.  The full description with an example is ``docs/recording-format.md``; in short:

Columns (``m`` axes, ``i = 0 .. m-1``; SI units; absent optional groups are absent columns)

=====================  ========  ===================================================
``t``                  s         time of the sample (monotonic)
``mode_i``             int8      axis mode written (1 position, 2 velocity, 3 torque)
``setpoint_i``         m|m/s|Nm  set-point written (length, cable speed or torque)
``feedforward_i``      N m       feed-forward torque written (0 in torque mode)
``length_i``           m         encoder cable length read
``velocity_i``         m/s       cable speed read
``torque_i``           N m       motor torque read
``force_i``            N         cable force (optional)
``imu_0..5``           m/s^2,    IMU specific force and angular rate, K_P (optional)
                       rad/s
``mocap_0..5``         m, rad    motion-capture pose (optional)
``pose_0..5``          m, rad    the controller's pose estimate (optional)
``ref_0..5``           m, rad    the reference pose (optional)
``tension_cmd_i``      N         commanded tensions (optional)
``status``             int8      0 ok, else the supervisor's/stack's code (optional)
=====================  ========  ===================================================

Metadata (the Parquet file's key--value metadata, one JSON object under ``cdpr``):
``format`` (``"cdpr-recording"``), ``version`` (1), ``robot`` (the robot file as a
dict), ``m``, ``sample_rate_hz``, ``control_mode``, ``notes``, ``created`` (ISO time),
``channels`` (which optional groups are present).

Crash safety: :class:`RecordingWriter` writes the rows into numbered part files
``part-00000.parquet``, ... in a directory ``NAME.cdpr/``, closing one part at least
every ``flush_seconds`` (default 1 s), so a killed process loses at most the rows of the
part being filled.  :meth:`RecordingWriter.close` merges the parts into ``run.parquet``
in the same directory and removes them.  :func:`read_recording` reads either form (and a
single ``.parquet`` file, and the CSV form of :func:`read_csv`).

This is the one module of ``cdpr`` that touches files: the format is shared by the
service (which writes it), the scenarios (which can write it) and the calibration tools
(which read it), so it lives in the lowest layer they all import.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from cdpr.types import FloatArray

__all__ = [
    "FORMAT",
    "VERSION",
    "Recording",
    "RecordingWriter",
    "RecordingError",
    "read_recording",
    "read_csv",
    "columns_for",
    "mode_codes",
    "MODE_NAMES",
]

FORMAT = "cdpr-recording"
VERSION = 1
#: ``mode_i`` values of the format and what they mean
MODE_NAMES = {1: "position", 2: "velocity", 3: "torque"}


def mode_codes(modes: Iterable[Any]) -> list[int]:
    """The format's ``mode_i`` codes (1 position, 2 velocity, 3 torque) of axis modes given
    as :class:`cdpr.signals.AxisMode` (CiA 402 values 8, 9, 10) or by name."""
    from cdpr.signals import AxisMode

    code = {AxisMode.POSITION: 1, AxisMode.VELOCITY: 2, AxisMode.TORQUE: 3}
    out = []
    for md in modes:
        am = AxisMode[md.upper()] if isinstance(md, str) else AxisMode(int(md))
        out.append(code[am])
    return out
_PER_AXIS = ("mode", "setpoint", "feedforward", "length", "velocity", "torque")
_OPTIONAL_AXIS = ("force", "tension_cmd")
_OPTIONAL_SIX = ("imu", "mocap", "pose", "ref")


class RecordingError(ValueError):
    """A recording (or CSV) that does not follow the format; the message says what."""


def columns_for(m: int, channels: Iterable[str] = ()) -> list[str]:
    """Column names of a recording with ``m`` axes and the optional ``channels``
    (any of ``force``, ``tension_cmd``, ``imu``, ``mocap``, ``pose``, ``ref``, ``status``)."""
    ch = set(channels)
    unknown = ch - set(_OPTIONAL_AXIS) - set(_OPTIONAL_SIX) - {"status"}
    if unknown:
        raise RecordingError(f"unknown channels {sorted(unknown)}")
    cols = ["t"]
    for name in _PER_AXIS:
        cols += [f"{name}_{i}" for i in range(m)]
    for name in _OPTIONAL_AXIS:
        if name in ch:
            cols += [f"{name}_{i}" for i in range(m)]
    for name in _OPTIONAL_SIX:
        if name in ch:
            cols += [f"{name}_{k}" for k in range(6)]
    if "status" in ch:
        cols.append("status")
    return cols


@dataclass
class Recording:
    """A run read back: ``data`` column name -> (N,) array, ``meta`` the metadata dict."""

    data: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def m(self) -> int:
        """Number of axes."""
        return int(self.meta.get("m", sum(1 for k in self.data if k.startswith("length_"))))

    @property
    def t(self) -> FloatArray:
        """Sample times (N,), s."""
        return np.asarray(self.data["t"], dtype=float)

    def axis(self, name: str) -> np.ndarray:
        """The per-axis group ``name`` as an (N, m) array (e.g. ``"length"``)."""
        cols = [f"{name}_{i}" for i in range(self.m)]
        missing = [c for c in cols if c not in self.data]
        if missing:
            raise RecordingError(f"recording has no channel '{name}' (missing {missing[0]})")
        return np.column_stack([self.data[c] for c in cols])

    def six(self, name: str) -> FloatArray | None:
        """The 6-vector group ``name`` (``imu``, ``mocap``, ``pose``, ``ref``) as (N, 6), or None."""
        if f"{name}_0" not in self.data:
            return None
        return np.column_stack([self.data[f"{name}_{k}"] for k in range(6)]).astype(float)

    def __len__(self) -> int:
        return int(self.data["t"].shape[0])


def _check_table(data: Mapping[str, np.ndarray], m: int, origin: str) -> None:
    need = ["t"] + [f"{n}_{i}" for n in _PER_AXIS for i in range(m)]
    missing = [c for c in need if c not in data]
    if missing:
        raise RecordingError(f"{origin}: missing column '{missing[0]}' (format {FORMAT} v{VERSION})")
    t = np.asarray(data["t"], dtype=float)
    if t.size and (not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0)):
        bad = int(np.nonzero(~np.isfinite(t) | np.r_[False, np.diff(t) <= 0])[0][0])
        raise RecordingError(f"{origin}: column 't' must be finite and increasing (row {bad})")


class RecordingWriter:
    """Write a recording in parts, crash-safe to within ``flush_seconds``.

    Parameters
    ----------
    path : directory to create (``.cdpr`` is appended if missing); must not exist
    m : number of axes
    robot : the robot file as a dict (stored in the metadata)
    sample_rate_hz : control rate
    channels : optional groups present (see :func:`columns_for`)
    control_mode : free text, e.g. ``"torque"`` or ``"position"``
    notes : free text
    flush_seconds : longest time (of recorded ``t``) between two closed parts
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        m: int,
        robot: Mapping[str, Any] | None = None,
        sample_rate_hz: float = 1000.0,
        channels: Iterable[str] = (),
        control_mode: str = "",
        notes: str = "",
        flush_seconds: float = 1.0,
    ) -> None:
        p = Path(path)
        if p.suffix != ".cdpr":
            p = p.with_name(p.name + ".cdpr")
        if p.exists():
            raise FileExistsError(f"recording {p} exists already; nothing was overwritten")
        if not (math.isfinite(flush_seconds) and flush_seconds > 0):
            raise ValueError(f"flush_seconds: must be > 0, got {flush_seconds}")
        p.mkdir(parents=True)
        self.path = p
        self.m = int(m)
        self.columns = columns_for(self.m, channels)
        self._index = {c: k for k, c in enumerate(self.columns)}
        self.meta = {
            "format": FORMAT, "version": VERSION, "robot": dict(robot or {}), "m": self.m,
            "sample_rate_hz": float(sample_rate_hz), "control_mode": control_mode, "notes": notes,
            "created": _dt.datetime.now(_dt.UTC).isoformat(), "channels": sorted(set(channels)),
        }  # fmt: skip
        (p / "meta.json").write_text(json.dumps(self.meta, indent=1))
        self.flush_seconds = float(flush_seconds)
        cap = max(16, int(math.ceil(sample_rate_hz * flush_seconds)) + 1)
        self._buf = np.empty((cap, len(self.columns)))
        self._n = 0
        self._part = 0
        self._t_part0: float | None = None
        self.rows = 0
        self.closed = False

    def column_index(self, name: str) -> int:
        """Position of column ``name`` in a row given to :meth:`append`."""
        return self._index[name]

    def append(self, row: npt.ArrayLike) -> None:
        """Add one row (values in :attr:`columns` order); closes a part when due."""
        if self.closed:
            raise RecordingError(f"recording {self.path} is closed")
        r = np.asarray(row, dtype=float)
        if r.shape != (len(self.columns),):
            raise RecordingError(f"row must have {len(self.columns)} values, got {r.shape}")
        t = float(r[0])
        if self._t_part0 is None:
            self._t_part0 = t
        if self._n == self._buf.shape[0]:
            self._buf = np.concatenate([self._buf, np.empty_like(self._buf)])
        self._buf[self._n] = r
        self._n += 1
        self.rows += 1
        if t - self._t_part0 >= self.flush_seconds:
            self.flush()

    def flush(self) -> None:
        """Close the current part file (if it has rows)."""
        if self._n == 0:
            return
        import pyarrow as pa
        import pyarrow.parquet as pq

        block = self._buf[: self._n]
        arrays = [pa.array(_typed(c, block[:, k])) for k, c in enumerate(self.columns)]
        table = pa.Table.from_arrays(arrays, names=self.columns)
        table = table.replace_schema_metadata({"cdpr": json.dumps(self.meta)})
        tmp = self.path / f"part-{self._part:05d}.parquet.tmp"
        pq.write_table(table, tmp)
        os.replace(tmp, self.path / f"part-{self._part:05d}.parquet")  # atomic: whole parts only
        self._part += 1
        self._n = 0
        self._t_part0 = None

    def close(self) -> Path:
        """Flush, merge the parts into ``run.parquet`` and remove them; returns that file."""
        if self.closed:
            return self.path / "run.parquet"
        self.flush()
        import pyarrow.parquet as pq

        parts = sorted(self.path.glob("part-*.parquet"))
        out = self.path / "run.parquet"
        if parts:
            import pyarrow as pa

            table = pa.concat_tables([pq.read_table(p) for p in parts])
            table = table.replace_schema_metadata({"cdpr": json.dumps(self.meta)})
            pq.write_table(table, self.path / "run.parquet.tmp")
            os.replace(self.path / "run.parquet.tmp", out)
            for p in parts:
                p.unlink()
        self.closed = True
        return out


def _typed(name: str, col: np.ndarray) -> np.ndarray:
    if name.startswith("mode_") or name == "status":
        return col.astype(np.int8)
    return col


def read_recording(path: str | os.PathLike[str]) -> Recording:
    """Read a recording: a ``.cdpr`` directory (merged or still in parts), a ``.parquet``
    file, or a ``.csv`` file (:func:`read_csv`)."""
    p = Path(path)
    if p.suffix == ".csv":
        return read_csv(p)
    import pyarrow as pa
    import pyarrow.parquet as pq

    if p.is_dir():
        files = [p / "run.parquet"] if (p / "run.parquet").exists() else sorted(p.glob("part-*.parquet"))
        if not files:
            raise RecordingError(f"{p}: no run.parquet and no part files")
    elif p.exists():
        files = [p]
    else:
        raise RecordingError(f"{p}: no such recording")
    try:
        table = pa.concat_tables([pq.read_table(f) for f in files])
    except (pa.ArrowInvalid, OSError) as exc:
        raise RecordingError(f"{p}: not a readable Parquet recording ({exc})") from exc
    raw = (table.schema.metadata or {}).get(b"cdpr")
    meta = json.loads(raw) if raw else {}
    if meta and (meta.get("format") != FORMAT or int(meta.get("version", 0)) > VERSION):
        raise RecordingError(
            f"{p}: format {meta.get('format')} v{meta.get('version')} is not {FORMAT} <= v{VERSION}"
        )
    data = {name: table.column(name).to_numpy() for name in table.column_names}
    m = int(meta.get("m", sum(1 for k in data if k.startswith("length_"))))
    _check_table(data, m, str(p))
    return Recording(data, meta)


def read_csv(path: str | os.PathLike[str], meta: Mapping[str, Any] | None = None) -> Recording:
    """A recording from CSV: a header row with the column names of the format (any order,
    optional groups as in the Parquet form), then one row per sample; lines starting with
    ``#`` are comments.  ``meta`` supplies the metadata (``m`` is inferred from the
    ``length_i`` columns otherwise)."""
    p = Path(path)
    try:
        lines = [ln.strip() for ln in p.read_text(encoding="utf-8").splitlines()]
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordingError(f"{p}: cannot read CSV ({exc})") from exc
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    if not lines:
        raise RecordingError(f"{p}: no header row with column names")
    names = [c.strip() for c in lines[0].split(",")]
    rows = []
    for k, ln in enumerate(lines[1:], start=1):
        cells = ln.split(",")
        if len(cells) != len(names):
            raise RecordingError(f"{p}: data row {k} has {len(cells)} values for {len(names)} columns")
        try:
            rows.append([float(c) for c in cells])
        except ValueError as exc:
            raise RecordingError(f"{p}: data row {k}: {exc}") from None
    table = np.array(rows, dtype=float).reshape(-1, len(names))
    data = {name: table[:, k] for k, name in enumerate(names)}
    md = dict(meta or {})
    m = int(md.get("m", sum(1 for k in data if k.startswith("length_"))))
    md.setdefault("m", m)
    md.setdefault("format", FORMAT)
    md.setdefault("version", VERSION)
    _check_table(data, m, str(p))
    return Recording(data, md)
