r"""Modal analysis of the finite-element cable with fixed ends, thesis (4.9)--(4.16).

Free undamped vibration about the static sag equilibrium, (4.8)--(4.9),

.. math::  M \ddot\eta + K \eta = 0,

with the fixed end points removed (their rows and columns cancelled, as §4.1 prescribes:
the holonomic constraints ``eta_1 = eta_n = 0``).  ``K`` is the tangent stiffness (2.36)
at the equilibrium (:meth:`cdpr.cables.fem.FemCable.tangent_stiffness`) and ``M`` the
diagonal lumped mass.  The generalised symmetric eigenproblem ``K psi = omega^2 M psi`` is
solved by :func:`scipy.linalg.eigh`; its eigenvectors ``Psi`` satisfy

.. math::  \Psi^T M \Psi = I, \qquad \Psi^T K \Psi = \operatorname{diag}(\omega_1^2, \ldots),

which are (4.12)--(4.13).  (The thesis writes ``Psi^{-1} M Psi`` for the congruence
``Psi^T M Psi``, and its (4.14) ``Psi = diag(1/sqrt(m_k))`` is only the mass scaling
``M^{-1/2}``; the full transformation is ``M^{-1/2}`` times the orthonormal eigenvectors of
``M^{-1/2} K M^{-1/2}``.)

Each mode is labelled by where its kinetic energy sits in the cable frame ``K_C``
(:func:`cdpr.cables.fem.cable_frame`): ``x_C`` *out-of-plane*, ``y_C`` *longitudinal*,
``z_C`` *in-plane* (Fig. 4.4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigh

from cdpr.cables.fem import FemCable
from cdpr.types import FloatArray

__all__ = ["LABELS", "Modes", "modal_analysis"]

LABELS = ("out-of-plane", "longitudinal", "in-plane")


@dataclass(frozen=True)
class Modes:
    """Eigenfrequencies and mode shapes of a cable, lowest first.

    Attributes
    ----------
    omega : (k,) eigenfrequencies in rad/s
    shapes : (k, n-2, 3) mass-normalised mode shapes of the free points in ``K_W``
        (m per sqrt(kg) -- ``Psi`` of (4.10)--(4.13))
    shapes_cable : (k, n-2, 3) the same in the cable frame ``K_C``
    fractions : (k, 3) share of each mode's modal mass along ``x_C, y_C, z_C``
    labels : per mode ``"out-of-plane"``, ``"longitudinal"`` or ``"in-plane"``
    """

    omega: FloatArray
    shapes: FloatArray
    shapes_cable: FloatArray
    fractions: FloatArray
    labels: tuple[str, ...]

    @property
    def frequencies_hz(self) -> FloatArray:
        """(k,) eigenfrequencies in Hz."""
        out: FloatArray = self.omega / (2.0 * np.pi)
        return out

    def family(self, label: str, count: int | None = None) -> FloatArray:
        """Eigenfrequencies (Hz) of the modes labelled ``label``, lowest first (at most ``count``)."""
        if label not in LABELS:
            raise ValueError(f"label must be one of {LABELS}, got {label!r}")
        f = self.frequencies_hz[np.array([lab == label for lab in self.labels], dtype=bool)]
        return f if count is None else f[:count]

    def fundamental(self, label: str) -> float:
        """Lowest eigenfrequency (Hz) of family ``label``; ``ValueError`` when there is none."""
        f = self.family(label, 1)
        if f.size == 0:
            raise ValueError(f"no {label} mode among the {len(self.labels)} computed")
        return float(f[0])


def modal_analysis(cable: FemCable, x_eq: FloatArray, count: int | None = None) -> Modes:
    """Modes of ``cable`` with fixed ends about the equilibrium ``x_eq`` (n, 3) m, (4.9)--(4.16).

    ``count`` limits the result to the lowest modes (default: all ``3(n-2)``).
    """
    if count is not None and not (isinstance(count, int) and count >= 1):
        raise ValueError(f"count must be an integer >= 1, got {count!r}")
    K = cable.tangent_stiffness(x_eq)
    m = np.repeat(cable.masses[1:-1], 3)
    nf = K.shape[0]
    sel = None if count is None else (0, min(count, nf) - 1)
    w2, psi = eigh(K, np.diag(m), subset_by_index=sel)
    w2 = np.clip(w2, 0.0, None)
    k = w2.shape[0]
    shapes = psi.T.reshape(k, -1, 3)
    shapes_c = shapes @ cable.frame.T
    mj = cable.masses[1:-1]
    frac = np.einsum("j,kjd->kd", mj, shapes_c**2)
    frac /= frac.sum(axis=1, keepdims=True)
    labels = tuple(LABELS[int(i)] for i in np.argmax(frac, axis=1))
    return Modes(omega=np.sqrt(w2), shapes=shapes, shapes_cable=shapes_c, fractions=frac, labels=labels)
