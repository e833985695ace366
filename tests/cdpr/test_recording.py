"""The recording format: round trip, crash safety of the parts, CSV, clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cdpr.recording import RecordingError, RecordingWriter, columns_for, read_csv, read_recording
from cdpr.telemetry import StateMessage, decode, encode


def _rows(n: int, m: int, cols: list[str], rate: float = 100.0) -> np.ndarray:
    rng = np.random.default_rng(1)
    R = rng.normal(size=(n, len(cols)))
    R[:, 0] = np.arange(n) / rate
    for i in range(m):
        R[:, cols.index(f"mode_{i}")] = 3
    return R


def test_round_trip_with_metadata(tmp_path) -> None:
    m = 3
    w = RecordingWriter(tmp_path / "run", m, robot={"name": "x"}, sample_rate_hz=100.0,
                        channels=("pose", "status"), control_mode="torque")  # fmt: skip
    R = _rows(350, m, w.columns)
    R[:, w.column_index("status")] = 0
    for r in R:
        w.append(r)
    assert len(list(w.path.glob("part-*.parquet"))) == 3  # one closed part per second
    out = w.close()
    assert out.name == "run.parquet" and not list(w.path.glob("part-*"))
    rec = read_recording(w.path)
    assert len(rec) == 350 and rec.m == 3
    np.testing.assert_array_equal(rec.axis("length"), R[:, [w.column_index(f"length_{i}") for i in range(m)]])
    assert rec.axis("mode").dtype == np.int8
    assert rec.six("pose").shape == (350, 6) and rec.six("imu") is None
    assert rec.meta["robot"] == {"name": "x"} and rec.meta["version"] == 1
    assert json.loads((w.path / "meta.json").read_text())["channels"] == ["pose", "status"]


def test_parts_survive_without_close(tmp_path) -> None:
    w = RecordingWriter(tmp_path / "crash", 2, sample_rate_hz=100.0)
    R = _rows(250, 2, w.columns)
    for r in R:
        w.append(r)
    # no close: as after SIGKILL. The closed parts hold every second that completed.
    rec = read_recording(w.path)
    n = len(rec)
    assert 200 <= n <= 204  # two whole parts of about one second; the third is lost
    np.testing.assert_array_equal(rec.t, R[:n, 0])


def test_writer_refuses_to_overwrite_and_checks_rows(tmp_path) -> None:
    RecordingWriter(tmp_path / "a", 2)
    with pytest.raises(FileExistsError, match="nothing was overwritten"):
        RecordingWriter(tmp_path / "a", 2)
    w = RecordingWriter(tmp_path / "b", 2)
    with pytest.raises(RecordingError, match="values"):
        w.append(np.zeros(3))
    with pytest.raises(RecordingError, match="unknown channels"):
        columns_for(2, ["vibes"])


def test_csv_with_comments_and_missing_column(tmp_path) -> None:
    cols = columns_for(2)
    R = _rows(5, 2, cols)
    p = tmp_path / "scope.csv"
    p.write_text(
        "# exported\n" + ",".join(cols) + "\n" + "\n".join(",".join(f"{v:.6g}" for v in r) for r in R)
    )
    rec = read_csv(p, meta={"sample_rate_hz": 100.0})
    assert rec.m == 2 and len(rec) == 5
    np.testing.assert_allclose(rec.axis("torque"), R[:, [cols.index("torque_0"), cols.index("torque_1")]],
                               rtol=1e-5)  # fmt: skip
    bad = tmp_path / "bad.csv"
    bad.write_text(",".join(c for c in cols if c != "torque_1") + "\n" + "\n".join(
        ",".join(f"{v:.6g}" for k, v in enumerate(r) if cols[k] != "torque_1") for r in R))  # fmt: skip
    with pytest.raises(RecordingError, match="missing column 'torque_1'"):
        read_csv(bad)
    back = tmp_path / "back.csv"
    R2 = R.copy()
    R2[3, 0] = R2[1, 0]
    back.write_text(",".join(cols) + "\n" + "\n".join(",".join(f"{v:.6g}" for v in r) for r in R2))
    with pytest.raises(RecordingError, match="increasing"):
        read_csv(back)


def test_state_message_round_trip_and_version_check() -> None:
    msg = StateMessage(robot="r", seq=3, t=1.5, lifecycle="active", mode="torque", status="ok",
                       pose=[0.0] * 6, rate=[0.0] * 6, reference=[0.1] * 6, tensions=[1.0, 2.0],
                       lengths=[1.0, 1.1], pos_error=float("nan"), orient_error=0.0)  # fmt: skip
    raw = encode(msg)
    assert b"NaN" not in raw  # strict JSON: non-finite numbers become null
    back = decode(raw)
    assert back.seq == 3 and back.reference == [0.1] * 6 and np.isnan(back.pos_error)
    d = json.loads(raw)
    d["future_field"] = 1
    assert decode(json.dumps(d)).seq == 3  # unknown keys are ignored
    d["v"] = 2
    with pytest.raises(ValueError, match="newer"):
        decode(json.dumps(d))
