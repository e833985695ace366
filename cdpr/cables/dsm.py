r"""Dynamic stiffness matrix of a sagging cable, thesis (2.41)--(2.50).

The linearised in-plane and out-of-plane vibration of a taut cable with a small parabolic
sag (Irvine, *Cable Structures*, MIT Press 1981, ch. 3; Starossek, "Dynamic stiffness
matrix of sagging cable", J. Eng. Mech. 117(12), 1991), one end fixed and the other moved
harmonically, gives the end's dynamic stiffness (2.46) in the chord frame of (2.41) --
``x`` along the chord, ``y`` out of the sag plane, ``z`` in it, perpendicular to the chord:

.. math::
    K_{xx} &= \frac{EA}{L_e}\,\frac{1}{1 + \frac{\lambda^2}{\Omega^2}(\kappa - 1)}, \qquad
    K_{xz} = K_{zx} = \frac{EA}{L_e}\,
        \frac{\tfrac12\epsilon(\kappa - 1)}{1 + \frac{\lambda^2}{\Omega^2}(\kappa - 1)},\\
    K_{zz} &= \frac{EA\,\epsilon^2}{L_e \lambda^2 \kappa}
      - \frac{EA}{L_e}\,\frac{\frac{\epsilon^2}{4\lambda^2}\Omega^2
        \left[\kappa + \frac{\lambda^2}{\Omega^2}(\kappa - 1)\right]}
        {1 + \frac{\lambda^2}{\Omega^2}(\kappa - 1)},
    \qquad K_{yy} = \frac{T}{L}\,\Omega\cot\Omega,

(2.47)--(2.49), with ``Omega = omega_c L sqrt(mu/T)``, ``omega_c = omega sqrt(1 - 2 i xi)``
(viscous damping ratio ``xi``), ``kappa = tan(Omega/2)/(Omega/2)``, the sag parameter
``epsilon = 8 d/L = mu g L cos(theta) / T`` and Irvine's parameter

.. math::  \lambda^2 = \left(\frac{\mu g L \cos\theta}{T}\right)^2 \frac{EA\,L}{T\,L_e},
    \qquad L_e = L\left(1 + \epsilon^2/8\right).

Here ``L`` is the chord length, ``theta`` the chord's inclination to the horizontal and
``T`` the cable tension (Irvine's ``H*``, the tension component along the chord; for a taut
cable the mean tension).  ``K_yy`` is not printed in the thesis; it is the string's
transverse end stiffness of the same derivation.  (2.49) was checked against a
derivation from Irvine's equations: it equals ``T/L Omega cot(Omega) + EA eps^2 (kappa-1)^2
/ (4 L_e [1 + lambda^2/Omega^2 (kappa-1)])``.

Resonances are the peaks of ``|K_zz(omega)|`` (§4.1, Figs. 4.14--4.16): the antisymmetric
in-plane modes ``Omega = 2 k pi`` and the symmetric ones, the roots of
``1 + lambda^2/Omega^2 (kappa - 1) = 0``, i.e. Irvine's equation
``tan(Omega/2) = Omega/2 - (4/lambda^2)(Omega/2)^3``.

Validity (2.50), Starossek 1991: ``lambda^2 <= 24`` and either ``theta <= 60 deg`` with
``d/L <= 1/80`` or ``theta <= 30 deg`` with ``d/L <= 1/33``.  (2.50) prints the first sag
bound as ``epsilon <= 0.01``; with ``epsilon = 8 d/L`` the stated ``d/L <= 1/80`` is
``epsilon <= 0.1``, which is used.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import brentq, minimize_scalar
from scipy.signal import find_peaks

from cdpr.types import FloatArray

__all__ = ["DsmValidity", "SaggingCable", "irvine_symmetric_roots"]


@dataclass(frozen=True)
class DsmValidity:
    """The limits (2.50) of the dynamic-stiffness model and whether a cable meets them.

    ``lambda2`` Irvine's parameter, ``epsilon = 8 d/L``, ``sag_ratio = d/L``, ``theta_deg``
    the chord inclination; ``checks`` names each condition and whether it holds.
    """

    lambda2: float
    epsilon: float
    sag_ratio: float
    theta_deg: float
    checks: dict[str, bool]

    @property
    def valid(self) -> bool:
        """``lambda^2 <= 24`` and one of the two inclination/sag conditions."""
        c = self.checks
        return c["lambda2 <= 24"] and (
            c["theta <= 60 deg and d/L <= 1/80"] or c["theta <= 30 deg and d/L <= 1/33"]
        )


def irvine_symmetric_roots(lambda2: float, count: int) -> FloatArray:
    """First ``count`` roots ``Omega > 0`` of ``tan(Omega/2) = Omega/2 - (4/lambda^2)(Omega/2)^3``.

    Irvine's equation of the symmetric in-plane modes.  Root ``k`` lies in
    ``((2k-1) pi, (2k+1) pi)`` (between the odd multiples of ``pi`` where the taut string's
    symmetric modes are, and the next); for ``lambda^2 -> 0`` it tends to ``(2k-1) pi``.
    """
    if not (math.isfinite(lambda2) and lambda2 > 0):
        raise ValueError(f"lambda2 must be > 0, got {lambda2}")
    if not (isinstance(count, int) and count >= 1):
        raise ValueError(f"count must be an integer >= 1, got {count!r}")

    # tan(u) - u + 4 u^3/lambda2 with u = Omega/2, written to stay finite between poles
    def f(u: float) -> float:
        return math.sin(u) - math.cos(u) * (u - 4.0 * u**3 / lambda2)

    roots: list[float] = []
    k = 1
    while len(roots) < count:
        lo, hi = (2 * k - 1) * math.pi / 2, (2 * k + 1) * math.pi / 2
        eps = 1e-12
        roots.append(2.0 * brentq(f, lo + eps, hi - eps, xtol=1e-15))
        k += 1
    return np.array(roots)


@dataclass(frozen=True)
class SaggingCable:
    """A sagging cable for the dynamic-stiffness model, SI units.

    Parameters
    ----------
    EA : axial stiffness E_C S_C in N
    mu : linear density in kg/m
    tension : static tension T (N), along the chord
    length : chord length L (m)
    inclination : chord angle theta to the horizontal (rad)
    gravity : g in m/s^2
    """

    EA: float
    mu: float
    tension: float
    length: float
    inclination: float = 0.0
    gravity: float = 9.81

    def __post_init__(self) -> None:
        for name in ("EA", "mu", "tension", "length"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val > 0):
                raise ValueError(f"{name} must be > 0, got {val}")
        if not (math.isfinite(self.inclination) and abs(self.inclination) <= math.pi / 2):
            raise ValueError(f"inclination must be in [-pi/2, pi/2] rad, got {self.inclination}")
        if not (math.isfinite(self.gravity) and self.gravity >= 0):
            raise ValueError(f"gravity must be >= 0, got {self.gravity}")

    @classmethod
    def between(
        cls,
        a: npt.ArrayLike,
        b: npt.ArrayLike,
        *,
        EA: float,
        mu: float,
        tension: float,
        gravity: float = 9.81,
    ) -> SaggingCable:
        """The cable on the chord from ``a`` to ``b`` (m, ``K_W``, ``z`` up)."""
        d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
        if d.shape != (3,):
            raise ValueError("a and b must be 3-vectors")
        L = float(np.linalg.norm(d))
        if L <= 0:
            raise ValueError("a and b must be distinct points")
        theta = math.asin(min(1.0, abs(float(d[2])) / L))
        return cls(EA=EA, mu=mu, tension=tension, length=L, inclination=theta, gravity=gravity)

    # --- parameters -------------------------------------------------------------------
    @property
    def epsilon(self) -> float:
        """Sag parameter ``epsilon = 8 d/L = mu g L cos(theta) / T`` (-)."""
        return self.mu * self.gravity * self.length * math.cos(self.inclination) / self.tension

    @property
    def sag(self) -> float:
        """Mid-span sag ``d`` (m) perpendicular to the chord, parabolic profile."""
        return self.epsilon * self.length / 8.0

    @property
    def effective_length(self) -> float:
        """``L_e = int (ds/dx)^3 dx = L (1 + epsilon^2/8)`` (m), Irvine (3.?) for the parabola."""
        return self.length * (1.0 + self.epsilon**2 / 8.0)

    @property
    def lambda2(self) -> float:
        """Irvine's parameter ``lambda^2 = epsilon^2 EA L / (T L_e)`` (-)."""
        return self.epsilon**2 * self.EA * self.length / (self.tension * self.effective_length)

    def string_frequency(self, k: int = 1) -> float:
        """Taut-string frequency ``k/(2L) sqrt(T/mu)`` in Hz."""
        return k / (2.0 * self.length) * math.sqrt(self.tension / self.mu)

    def validity(self) -> DsmValidity:
        """The limits (2.50), checked."""
        lam2 = self.lambda2
        th = math.degrees(abs(self.inclination))
        dl = self.sag / self.length
        checks = {
            "lambda2 <= 24": lam2 <= 24.0,
            "theta <= 60 deg and d/L <= 1/80": th <= 60.0 and dl <= 1.0 / 80.0,
            "theta <= 30 deg and d/L <= 1/33": th <= 30.0 and dl <= 1.0 / 33.0,
        }
        return DsmValidity(lambda2=lam2, epsilon=self.epsilon, sag_ratio=dl, theta_deg=th, checks=checks)

    # --- the dynamic stiffness ----------------------------------------------------------
    def omega_dimensionless(
        self, omega: npt.ArrayLike, damping_ratio: float = 0.0
    ) -> npt.NDArray[np.complex128]:
        """``Omega = omega sqrt(1 - 2 i xi) L sqrt(mu/T)`` for ``omega`` in rad/s."""
        if not (math.isfinite(damping_ratio) and 0 <= damping_ratio < 0.5):
            raise ValueError(f"damping_ratio must be in [0, 0.5), got {damping_ratio}")
        w = np.asarray(omega, dtype=float) * np.sqrt(1.0 - 2.0j * damping_ratio)
        out: npt.NDArray[np.complex128] = w * self.length * math.sqrt(self.mu / self.tension)
        return out

    def stiffness(self, omega: npt.ArrayLike, damping_ratio: float = 0.0) -> npt.NDArray[np.complex128]:
        """Dynamic stiffness (2.46) at ``omega`` (rad/s): (len(omega), 3, 3) complex, N/m.

        Chord frame of (2.41): index 0 along the chord, 1 out-of-plane, 2 in-plane.
        """
        w = np.atleast_1d(np.asarray(omega, dtype=float))
        if np.any(w <= 0) or not np.all(np.isfinite(w)):
            raise ValueError("omega must be finite and > 0 rad/s")
        Om = self.omega_dimensionless(w, damping_ratio)
        lam2 = self.lambda2
        eps = self.epsilon
        k0 = self.EA / self.effective_length
        kap = np.tan(Om / 2.0) / (Om / 2.0)
        den = 1.0 + lam2 / Om**2 * (kap - 1.0)
        K = np.zeros((w.shape[0], 3, 3), dtype=complex)
        K[:, 0, 0] = k0 / den
        K[:, 0, 2] = K[:, 2, 0] = k0 * 0.5 * eps * (kap - 1.0) / den
        K[:, 2, 2] = (
            k0 * eps**2 / (lam2 * kap)
            - k0 * (eps**2 / (4.0 * lam2)) * Om**2 * (kap + lam2 / Om**2 * (kap - 1.0)) / den
        )
        K[:, 1, 1] = self.tension / self.length * Om / np.tan(Om)
        return K

    def resonances(
        self,
        count: int = 4,
        *,
        damping_ratio: float = 0.002,
        f_max: float | None = None,
        component: str = "zz",
    ) -> FloatArray:
        """First ``count`` resonance frequencies (Hz): the peaks of ``|K_component(omega)|``.

        ``component`` is ``"zz"`` (in-plane, §4.1), ``"yy"`` (out-of-plane) or ``"xx"``
        (symmetric in-plane only).  The peaks are found with :func:`scipy.signal.find_peaks`
        on a grid fine enough for the damping ``damping_ratio`` and refined with a bounded
        scalar search.  ``f_max`` (Hz) bounds the search (default: ``count + 1`` string modes).
        """
        idx = {"xx": (0, 0), "yy": (1, 1), "zz": (2, 2)}
        if component not in idx:
            raise ValueError(f"component must be 'xx', 'yy' or 'zz', got {component!r}")
        if not (isinstance(count, int) and count >= 1):
            raise ValueError(f"count must be an integer >= 1, got {count!r}")
        if not (0 < damping_ratio < 0.5):
            raise ValueError(f"damping_ratio must be in (0, 0.5) for finite peaks, got {damping_ratio}")
        i, j = idx[component]
        f1 = self.string_frequency()
        fmax = (count + 1.5) * f1 * (2.0 if component == "xx" else 1.0) if f_max is None else float(f_max)
        df = min(0.25 * damping_ratio * f1, 0.01 * f1)
        f = np.arange(0.05 * f1, fmax, df)

        def mag(fr: float) -> float:
            return float(abs(self.stiffness(np.array([2.0 * math.pi * fr]), damping_ratio)[0, i, j]))

        vals = np.abs(self.stiffness(2.0 * math.pi * f, damping_ratio)[:, i, j])
        pk, _ = find_peaks(np.log(vals))
        out = []
        for p in pk[:count]:
            lo, hi = f[max(p - 1, 0)], f[min(p + 1, f.shape[0] - 1)]
            res = minimize_scalar(lambda fr: -mag(fr), bounds=(lo, hi), method="bounded",
                                  options={"xatol": 1e-9 * f1})  # fmt: skip
            out.append(float(res.x))
        if len(out) < count:
            raise ValueError(f"found {len(out)} resonances below {fmax:.3g} Hz, {count} asked; raise f_max")
        return np.array(out)
