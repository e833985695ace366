"""Arbitrary-order robust exact (sliding-mode) differentiator, thesis (3.29) and §4.2.6.

Levant's differentiator estimates a signal ``f`` and its first ``k`` derivatives in
finite time, exactly when the signal is noise-free and ``|f^(k+1)| <= L``.  The thesis
uses it (order ``k = 2``, ``L = 15``, ``lambda = 1.1, 1.5, 3``) to obtain the platform
velocities and accelerations from the forward-kinematics pose (§3.3.2, §4.2.6).

Continuous-time form
--------------------
Levant (2003), "Higher-order sliding modes, differentiation and output-feedback control",
Int. J. Control 76(9/10), recursive form (NOTES.md; thesis (3.29)), with
``sigma = z_0 - f``:

.. math::

    \\dot z_0 = v_0,\\; v_0 = -\\lambda_k L^{1/(k+1)} |\\sigma|^{k/(k+1)} \\mathrm{sign}\\,\\sigma + z_1

    \\dot z_j = v_j,\\; v_j = -\\lambda_{k-j} L^{1/(k+1-j)} |z_j - v_{j-1}|^{(k-j)/(k+1-j)}
               \\mathrm{sign}(z_j - v_{j-1}) + z_{j+1}, \\quad j = 1, \\dots, k-1

    \\dot z_k = -\\lambda_0 L\\, \\mathrm{sign}(z_k - v_{k-1})

Because ``z_j - v_{j-1}`` is, by the previous line, a positive multiple of
``|sigma|^{(k+1-j)/(k+1)} sign(sigma)``, the recursion collapses *exactly* (not only near
the sliding set) into the non-recursive form of Levant (2005), "Homogeneity approach to
high-order sliding mode design", Automatica 41(5):

.. math::

    \\dot z_j = -\\kappa_{k-j} L^{(j+1)/(k+1)} |\\sigma|^{(k-j)/(k+1)} \\mathrm{sign}\\,\\sigma
               + z_{j+1}, \\quad j = 0, \\dots, k-1, \\qquad
    \\dot z_k = -\\kappa_0 L\\, \\mathrm{sign}\\,\\sigma

    \\kappa_k = \\lambda_k, \\qquad \\kappa_m = \\lambda_m\\, \\kappa_{m+1}^{m/(m+1)}
    \\quad (m = k-1, \\dots, 0)

which is what is implemented.  ``lambdas`` is given in Levant's indexing
``(lambda_0, ..., lambda_k)``: ``lambda_0`` multiplies ``L sign`` in the last equation and
``lambda_k`` the first.  The thesis's values ``(1.1, 1.5, 3)`` (its reference [99]) are
``lambda_0 = 1.1, lambda_1 = 1.5, lambda_2 = 3`` and give the non-recursive gains
``kappa = (1.1, 1.5 sqrt(3) = 2.598, 3)``.  For other orders the default is the first
``k + 1`` entries of Levant's (2005) sequence ``1.1, 1.5, 3, 5, 8, 12``.

Discretisation
--------------
With the sampling step ``tau`` and ``sigma_n = z_0(t_n) - f(t_n)``, the homogeneous
discrete differentiator of Livne & Levant (2014), "Proper discretization of
homogeneity-based differentiators", Automatica 50(8), is

.. math::

    z_j(t_{n+1}) = z_j(t_n) - \\tau \\kappa_{k-j} L^{(j+1)/(k+1)}
                   |\\sigma_n|^{(k-j)/(k+1)} \\mathrm{sign}\\,\\sigma_n
                   + \\sum_{s=1}^{k-j} \\frac{\\tau^s}{s!} z_{j+s}(t_n),
                   \\quad j = 0, \\dots, k

(for ``j = k`` the sum is empty).  The ``s = 1`` term is explicit Euler; the ``s >= 2``
Taylor terms make the discrete dynamics homogeneous, so that without noise
``|z_j(t_n) - f^(j)(t_n)| <= mu_j L tau^(k+1-j)`` after a finite transient, and with
bounded sampling noise ``|eta| <= eps`` the error is ``O(L^{j/(k+1)} eps^{(k+1-j)/(k+1)})``.
``scheme="euler"`` keeps only ``s = 1`` (for comparison: it chatters at large ``L tau``).

Both updates are ``z <- T z - c(sigma)`` with a constant upper-triangular Toeplitz ``T``
(applied row-block-wise, so each channel's result does not depend on how many channels
are processed together); one call costs a handful of numpy operations for all channels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

from cdpr.types import FloatArray

__all__ = ["LEVANT_LAMBDAS", "DerivativeEstimate", "LevantDifferentiator", "differentiate"]

LEVANT_LAMBDAS: tuple[float, ...] = (1.1, 1.5, 3.0, 5.0, 8.0, 12.0)
"""Levant's (2005) recursive-form parameters ``lambda_0, lambda_1, ...`` (valid for k <= 5)."""

_SCHEMES = ("homogeneous", "euler")


@dataclass(frozen=True)
class DerivativeEstimate:
    """Differentiator output at one sample time ``t_n``.

    Attributes
    ----------
    value : (k+1, channels) estimates at ``t_n``; row ``j`` estimates ``f^(j)(t_n)``
        (units of ``f`` per s^j).  It is computed from the samples up to ``t_{n-1}``
        (Livne & Levant's accuracy bound holds for this value at ``t_n``).
    predicted : (k+1, channels) the new state, estimates at ``t_n + dt`` that also use
        the sample ``f(t_n)``
    """

    value: FloatArray
    predicted: FloatArray

    @property
    def order(self) -> int:
        """Highest derivative order ``k``."""
        return int(self.value.shape[0]) - 1

    def derivative(self, j: int) -> FloatArray:
        """(channels,) estimate of ``f^(j)(t_n)``."""
        out: FloatArray = self.value[j]
        return out


class LevantDifferentiator:
    """Levant's arbitrary-order robust exact differentiator, vectorised over channels.

    Thesis (3.29), non-recursive form (Levant 2005) discretised as in Livne & Levant
    (2014); see the module docstring for the exact equations.

    Parameters
    ----------
    order : highest derivative ``k >= 1`` to estimate (estimates ``f, f', ..., f^(k)``)
    L : Lipschitz constant of ``f^(k)``, i.e. a bound on ``|f^(k+1)|`` (units of ``f``
        per s^(k+1)); a scalar or one value per channel, ``(channels,)``
    lambdas : ``(lambda_0, ..., lambda_k)`` in Levant's recursive-form indexing
        (``lambda_0`` multiplies ``L sign`` in the last equation); default: the first
        ``k + 1`` of :data:`LEVANT_LAMBDAS`, i.e. the thesis's ``1.1, 1.5, 3`` for ``k = 2``
    dt : sampling step ``tau`` in s
    channels : number of independent signals differentiated together (e.g. 6 pose
        coordinates)
    scheme : ``"homogeneous"`` (Livne & Levant 2014, default) or ``"euler"``
    """

    def __init__(
        self,
        order: int = 2,
        L: float | npt.ArrayLike = 15.0,
        lambdas: Sequence[float] | None = None,
        dt: float = 1e-3,
        channels: int = 1,
        scheme: str = "homogeneous",
    ) -> None:
        if isinstance(order, bool) or not isinstance(order, int | np.integer) or order < 1:
            raise ValueError(f"order must be an integer >= 1, got {order!r}")
        k = int(order)
        if isinstance(channels, bool) or not isinstance(channels, int | np.integer) or channels < 1:
            raise ValueError(f"channels must be an integer >= 1, got {channels!r}")
        c = int(channels)
        if not (isinstance(dt, int | float | np.floating) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
        if scheme not in _SCHEMES:
            raise ValueError(f"scheme must be one of {_SCHEMES}, got {scheme!r}")
        if lambdas is None:
            if k + 1 > len(LEVANT_LAMBDAS):
                raise ValueError(
                    f"lambdas must be given for order > {len(LEVANT_LAMBDAS) - 1} (got order {k})"
                )
            lambdas = LEVANT_LAMBDAS[: k + 1]
        lam = np.asarray(lambdas, dtype=float)
        if lam.shape != (k + 1,) or not np.all(np.isfinite(lam)) or np.any(lam <= 0):
            raise ValueError(
                f"lambdas must be {k + 1} finite values > 0 (lambda_0..lambda_{k}), got {lambdas!r}"
            )
        L_arr = np.asarray(L, dtype=float)
        if L_arr.ndim == 0:
            L_arr = np.full(c, float(L_arr))
        if L_arr.shape != (c,) or not np.all(np.isfinite(L_arr)) or np.any(L_arr <= 0):
            raise ValueError(f"L must be finite and > 0, a scalar or of shape ({c},), got {L!r}")

        self.order = k
        self.channels = c
        self.dt = float(dt)
        self.scheme = scheme
        self.lambdas = lam
        self.L = L_arr
        # non-recursive gains kappa_m = lambda_m kappa_{m+1}^{m/(m+1)}, kappa_k = lambda_k
        kappa = np.empty(k + 1)
        kappa[k] = lam[k]
        for m in range(k - 1, -1, -1):
            kappa[m] = lam[m] * kappa[m + 1] ** (m / (m + 1))
        self.kappa = kappa
        j = np.arange(k + 1)
        # row j: tau kappa_{k-j} L^{(j+1)/(k+1)}, exponent of |sigma|: (k-j)/(k+1)
        self._gain = self.dt * kappa[k - j][:, None] * L_arr[None, :] ** ((j + 1) / (k + 1))[:, None]
        self._shape = (c,)
        smax = k if scheme == "homogeneous" else 1
        # Taylor coefficients tau^s / s!, s = 1..smax (s = 1 alone: explicit Euler)
        self._taylor_c = np.array([self.dt**s / math.factorial(s) for s in range(1, smax + 1)])
        self._z: FloatArray | None = None

    @property
    def state(self) -> FloatArray | None:
        """(k+1, channels) current estimates (a copy), or ``None`` before the first sample."""
        return None if self._z is None else self._z.copy()

    def _check_signal(self, f: npt.ArrayLike, name: str) -> FloatArray:
        x = np.asarray(f, dtype=float)
        if x.shape != self._shape:
            if x.ndim == 0 and self.channels == 1:
                x = x.reshape(1)
            else:
                raise ValueError(f"{name} must have shape ({self.channels},), got {x.shape}")
        # fast path: a finite sum implies finite entries; check element-wise only otherwise
        if not math.isfinite(x.sum()) and not np.isfinite(x).all():
            raise ValueError(f"{name} must be finite, got {x!r}")
        return x

    def reset(self, f0: npt.ArrayLike, derivatives: npt.ArrayLike | None = None) -> None:
        """Initialise ``z_0 = f0`` and ``z_1..z_k`` to ``derivatives`` (default 0).

        Parameters
        ----------
        f0 : (channels,) initial signal estimate
        derivatives : (k, channels) initial estimates of ``f', ..., f^(k)``, or ``None``
        """
        z = np.zeros((self.order + 1, self.channels))
        z[0] = self._check_signal(f0, "f0")
        if derivatives is not None:
            d = np.asarray(derivatives, dtype=float)
            if d.shape != (self.order, self.channels) or not np.all(np.isfinite(d)):
                raise ValueError(
                    f"derivatives must be finite of shape ({self.order}, {self.channels}), got {d.shape}"
                )
            z[1:] = d
        self._z = z

    def update(self, f: npt.ArrayLike) -> DerivativeEstimate:
        """Feed the sample ``f(t_n)`` (channels,) and advance one step ``dt``.

        Before the first :meth:`reset` the state is initialised with ``z_0 = f``, higher
        derivatives 0.  Returns the estimates at ``t_n`` and the new state (``t_n + dt``).
        """
        x = self._check_signal(f, "f")
        z = self._z
        if z is None:
            self.reset(x)
            z = self._z
            assert z is not None
        z_new = _levant_step(z, x, self._gain, self._taylor_c)
        self._z = z_new
        return DerivativeEstimate(value=z, predicted=z_new)


@numba.njit(cache=True)
def _levant_step(z: FloatArray, x: FloatArray, gain: FloatArray, taylor: FloatArray) -> FloatArray:
    """One step of the discretised differentiator (see the module docstring), compiled.

    ``z`` (k+1, c) state, ``x`` (c,) sample, ``gain[j] = tau kappa_{k-j} L^{(j+1)/(k+1)}``,
    ``taylor[s-1] = tau^s / s!``.  Per channel: ``z_j <- z_j - gain_j |sigma|^{(k-j)/(k+1)}
    sign(sigma) + sum_s taylor_s z_{j+s}`` with ``sigma = z_0 - x``; channels are
    independent (each computed the same way whatever their number).
    """
    k = z.shape[0] - 1
    zn = np.empty_like(z)
    for ch in range(z.shape[1]):
        sg = z[0, ch] - x[ch]
        p = 1.0 if sg > 0.0 else (-1.0 if sg < 0.0 else 0.0)
        r = abs(sg) ** (1.0 / (k + 1))
        for j in range(k, -1, -1):  # row j: |sigma|^{(k-j)/(k+1)} sign(sigma)
            zn[j, ch] = z[j, ch] - gain[j, ch] * p
            p *= r
        for si in range(taylor.shape[0]):
            sft = si + 1
            for j in range(k + 1 - sft):
                zn[j, ch] += taylor[si] * z[j + sft, ch]
    return zn


def differentiate(signal: npt.ArrayLike, dt: float, **params: Any) -> FloatArray:
    """Run a :class:`LevantDifferentiator` over a sampled signal (offline helper).

    Parameters
    ----------
    signal : (N,) or (N, channels) samples ``f(t_0 + n dt)``
    dt : sampling step in s
    **params : ``order``, ``L``, ``lambdas``, ``scheme`` of :class:`LevantDifferentiator`

    Returns
    -------
    (N, k+1, channels) array; ``out[n, j]`` estimates ``f^(j)(t_n)`` (from samples up to
    ``t_{n-1}``; ``out[0]`` is the initial state ``z_0 = f(t_0)``, derivatives 0)
    """
    y = np.asarray(signal, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    if y.ndim != 2 or y.shape[0] < 1:
        raise ValueError(f"signal must have shape (N,) or (N, channels) with N >= 1, got {y.shape}")
    if not np.all(np.isfinite(y)):
        raise ValueError("signal must be finite")
    if "channels" in params and params["channels"] != y.shape[1]:
        raise ValueError(f"channels={params['channels']} does not match the signal's {y.shape[1]} columns")
    params = {**params, "channels": y.shape[1]}
    d = LevantDifferentiator(dt=dt, **params)
    d.reset(y[0])
    out = np.empty((y.shape[0], d.order + 1, y.shape[1]))
    for n in range(y.shape[0]):
        out[n] = d.update(y[n]).value
    return out
