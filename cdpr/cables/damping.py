r"""Damping ratios from a measured or simulated decay: the logarithmic decrement, thesis (4.2)--(4.7).

For a free decay ``eta(t) = A exp(-zeta omega t) cos(omega sqrt(1 - zeta^2) t + phi)`` the ratio
of two successive peaks one damped period apart gives the logarithmic decrement

.. math::  \nu = \ln\frac{\bar\eta(k)}{\bar\eta(k+1)} = \frac{2\pi\zeta}{\sqrt{1-\zeta^2}},
    \qquad \zeta = \frac{1}{\sqrt{1 + (2\pi/\nu)^2}},

(4.5)--(4.7) and (4.2)--(4.4) (one of each per axis of the cable frame; e.g. Inman,
*Engineering Vibration*, §1.6).  :func:`log_decrement` isolates one mode of a record (an
optional zero-phase Butterworth band-pass around it, :func:`scipy.signal.sosfiltfilt`),
picks one peak per damped period with :func:`scipy.signal.find_peaks`, and estimates
``nu`` from the straight line through ``ln(peak)`` over time -- the least-squares average of
the per-pair decrements (4.5), far less sensitive to noise than a single pair.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.signal import butter, find_peaks, sosfiltfilt

from cdpr.types import FloatArray

__all__ = ["DecayEstimate", "zeta_from_log_decrement", "log_decrement_from_zeta", "log_decrement"]


def zeta_from_log_decrement(nu: float) -> float:
    """Damping ratio from the logarithmic decrement ``nu`` (-), thesis (4.2)."""
    if not (math.isfinite(nu) and nu >= 0):
        raise ValueError(f"nu must be >= 0, got {nu}")
    if nu == 0.0:
        return 0.0
    return 1.0 / math.sqrt(1.0 + (2.0 * math.pi / nu) ** 2)


def log_decrement_from_zeta(zeta: float) -> float:
    """Logarithmic decrement ``nu = 2 pi zeta / sqrt(1 - zeta^2)`` of the damping ratio ``zeta``."""
    if not (math.isfinite(zeta) and 0 <= zeta < 1):
        raise ValueError(f"zeta must be in [0, 1), got {zeta}")
    return 2.0 * math.pi * zeta / math.sqrt(1.0 - zeta**2)


@dataclass(frozen=True)
class DecayEstimate:
    """Outcome of :func:`log_decrement`.

    Attributes
    ----------
    zeta : damping ratio (4.2) from the fitted decrement
    nu : logarithmic decrement per damped period (-)
    frequency_hz : damped frequency from the peak spacing (Hz)
    decay_rate : ``zeta omega`` in 1/s, the slope of ``ln(peak)`` over time
    peak_times : (k,) s
    peak_values : (k,) signal units
    zeta_pairs : (k-1,) damping ratios of each pair of successive peaks, (4.5) and (4.2)
    """

    zeta: float
    nu: float
    frequency_hz: float
    decay_rate: float
    peak_times: FloatArray
    peak_values: FloatArray
    zeta_pairs: FloatArray


def log_decrement(
    signal: npt.ArrayLike,
    dt: float,
    *,
    band: tuple[float, float] | None = None,
    frequency_hz: float | None = None,
    min_peaks: int = 4,
    floor: float = 0.02,
) -> DecayEstimate:
    """Damping ratio of the decaying oscillation in ``signal`` sampled every ``dt`` s.

    Parameters
    ----------
    signal : (N,) the decay (any unit), starting after the excitation
    dt : sample time in s
    band : ``(f_lo, f_hi)`` Hz: band-pass the record around one mode first (4th-order
        Butterworth, zero phase); the filter's start-up at both edges (three periods of
        ``f_lo`` or two time constants ``1/(f_hi - f_lo)``, the longer) is dropped
    frequency_hz : the mode's frequency if known, else the highest peak of the spectrum
    min_peaks : fewest peaks accepted
    floor : peaks below ``floor`` times the largest one are left out (noise, numerical floor)
    """
    x = np.asarray(signal, dtype=float)
    if x.ndim != 1 or x.shape[0] < 16 or not np.all(np.isfinite(x)):
        raise ValueError("signal must be a finite 1-D record of at least 16 samples")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be > 0 s, got {dt}")
    fs = 1.0 / dt
    x = x - x.mean()
    if band is not None:
        lo, hi = float(band[0]), float(band[1])
        if not (0 < lo < hi < 0.5 * fs):
            raise ValueError(f"band must satisfy 0 < f_lo < f_hi < fs/2 = {0.5 * fs:g} Hz, got {band!r}")
        sos = butter(4, [lo, hi], btype="bandpass", fs=fs, output="sos")
        x = sosfiltfilt(sos, x)
        # drop the filter's start-up: three periods of f_lo, or two time constants of the band
        trim = int(math.ceil(max(3.0 / lo, 2.0 / (hi - lo)) * fs))
        if x.shape[0] <= 2 * trim + 16:
            raise ValueError(
                "signal too short for the band-pass edges (max(3/f_lo, 2/(f_hi - f_lo)) each side)"
            )
        x = x[trim:-trim]
        t_off = trim * dt
    else:
        t_off = 0.0
    if frequency_hz is None:
        w = np.hanning(x.shape[0])
        spec = np.abs(np.fft.rfft(x * w))
        freqs = np.fft.rfftfreq(x.shape[0], dt)
        spec[0] = 0.0
        f0 = float(freqs[int(np.argmax(spec))])
    else:
        f0 = float(frequency_hz)
    if not (f0 > 0 and math.isfinite(f0)):
        raise ValueError(f"frequency_hz must be > 0, got {frequency_hz}")
    dist = max(1, int(0.7 * fs / f0))
    pk, _ = find_peaks(x, distance=dist)
    if not (0 <= floor < 1):
        raise ValueError(f"floor must be in [0, 1), got {floor}")
    pk = pk[x[pk] > 0]
    if pk.shape[0]:
        pk = pk[x[pk] > floor * x[pk].max()]
    if pk.shape[0] < min_peaks:
        raise ValueError(
            f"found {pk.shape[0]} peaks, need at least {min_peaks}: record too short or not decaying"
        )
    tp = pk * dt + t_off
    yp = x[pk]
    slope, _ = np.polyfit(tp, np.log(yp), 1)
    Td = float(np.median(np.diff(tp)))
    nu = -slope * Td
    pairs = np.log(yp[:-1] / yp[1:]) * (Td / np.diff(tp))
    zp = np.array([zeta_from_log_decrement(max(float(p), 0.0)) for p in pairs])
    return DecayEstimate(
        zeta=zeta_from_log_decrement(max(nu, 0.0)),
        nu=float(nu),
        frequency_hz=1.0 / Td,
        decay_rate=float(-slope),
        peak_times=tp,
        peak_values=yp,
        zeta_pairs=zp,
    )
