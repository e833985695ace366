"""Tests for cdpr.cables.dsm: the dynamic stiffness (2.46)-(2.49), Irvine's equation, validity (2.50)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr.cables.dsm import SaggingCable, irvine_symmetric_roots
from cdpr.cables.fem import FemCable
from cdpr.cables.modal import modal_analysis
from cdpr.config import load_robot

CRS = load_robot("crs_cable")
EA = CRS.cable.axial_stiffness
MU = CRS.cable.linear_density


def irvine(Om: float, lam2: float) -> float:
    """``tan(Omega/2) - Omega/2 + (4/lambda^2)(Omega/2)^3`` scaled to stay finite."""
    u = Om / 2
    return math.sin(u) - math.cos(u) * (u - 4 * u**3 / lam2)


@pytest.mark.parametrize("T", [600.0, 2600.0, 7700.0])
def test_peaks_of_K_zz_are_irvines_in_plane_modes(T: float) -> None:
    sc = SaggingCable.between(CRS.a[0], CRS.b[0], EA=EA, mu=MU, tension=T)
    lam2 = sc.lambda2
    f = sc.resonances(6, damping_ratio=1e-4)
    Om = 2 * np.pi * f * sc.length * math.sqrt(MU / T)
    # symmetric and antisymmetric alternate; the antisymmetric ones sit at 2 k pi
    sym = [Om[i] for i in range(6) if abs(Om[i] / (2 * np.pi) - round(Om[i] / (2 * np.pi))) > 1e-3]
    anti = [Om[i] for i in range(6) if abs(Om[i] / (2 * np.pi) - round(Om[i] / (2 * np.pi))) <= 1e-3]
    assert len(sym) >= 2 and len(anti) >= 2
    np.testing.assert_allclose(anti, 2 * np.pi * np.arange(1, len(anti) + 1), rtol=1e-5)
    for o in sym:
        assert abs(irvine(o, lam2)) < 1e-4 * (o / 2) ** 3 * 4 / lam2
    np.testing.assert_allclose(sym, irvine_symmetric_roots(lam2, len(sym)), rtol=1e-5)


def test_irvine_roots_cross_over_at_lambda2_4_pi2() -> None:
    # the first symmetric mode equals the first antisymmetric one (2 pi) at lambda^2 = 4 pi^2
    assert irvine_symmetric_roots(4 * math.pi**2, 1)[0] == pytest.approx(2 * math.pi, rel=1e-9)
    # taut limit: the string's odd modes
    np.testing.assert_allclose(
        irvine_symmetric_roots(1e-6, 3), [math.pi, 3 * math.pi, 5 * math.pi], rtol=1e-6
    )
    r = irvine_symmetric_roots(10.0, 3)
    assert all(abs(irvine(o, 10.0)) < 1e-10 for o in r)
    with pytest.raises(ValueError, match="lambda2"):
        irvine_symmetric_roots(0.0, 2)


def test_stiffness_forms_and_out_of_plane_poles() -> None:
    sc = SaggingCable(EA=EA, mu=MU, tension=2600.0, length=7.35, inclination=0.39)
    w = 2 * np.pi * np.array([1.3, 2.9, 5.5, 9.1])
    K = sc.stiffness(w)
    Om = sc.omega_dimensionless(w).real
    kap = np.tan(Om / 2) / (Om / 2)
    den = 1 + sc.lambda2 / Om**2 * (kap - 1)
    # (2.49) equals T/L Omega cot Omega + EA eps^2 (kappa - 1)^2 / (4 L_e den)
    alt = sc.tension / sc.length * Om / np.tan(Om) + EA * sc.epsilon**2 * (kap - 1) ** 2 / (
        4 * sc.effective_length * den
    )
    np.testing.assert_allclose(K[:, 2, 2].real, alt, rtol=1e-9)
    np.testing.assert_allclose(K[:, 0, 2], K[:, 2, 0])
    # static limit: the elastic-catenary axial stiffness EA/L_e / (1 + lambda^2/12)
    K0 = sc.stiffness(np.array([0.1]))[0, 0, 0].real  # Omega ~ 0.01: kappa - 1 = Omega^2/12 (1 + O(Omega^2))
    assert K0 == pytest.approx(EA / sc.effective_length / (1 + sc.lambda2 / 12), rel=1e-4)
    # out-of-plane: the string's modes k/(2L) sqrt(T/mu)
    np.testing.assert_allclose(
        sc.resonances(3, component="yy", damping_ratio=1e-4),
        [sc.string_frequency(k) for k in (1, 2, 3)],
        rtol=1e-5,
    )


def test_validity_limits_2_50() -> None:
    taut = SaggingCable(EA=EA, mu=MU, tension=4500.0, length=7.35, inclination=0.39).validity()
    assert taut.valid and all(taut.checks.values())
    slack = SaggingCable(EA=EA, mu=MU, tension=150.0, length=7.35, inclination=0.39).validity()
    assert not slack.valid and not slack.checks["lambda2 <= 24"] and slack.lambda2 > 24
    steep = SaggingCable(EA=EA, mu=MU, tension=4500.0, length=7.35, inclination=math.radians(70)).validity()
    assert not steep.valid and steep.theta_deg == pytest.approx(70.0)
    mid = SaggingCable(EA=1e7, mu=MU, tension=330.0, length=7.35, inclination=math.radians(20)).validity()
    assert 1 / 80 < mid.sag_ratio <= 1 / 33
    assert mid.checks["theta <= 30 deg and d/L <= 1/33"] and not mid.checks["theta <= 60 deg and d/L <= 1/80"]


def test_fem_converges_to_the_dsm_in_plane_modes() -> None:
    a, b = CRS.a[0], CRS.b[0]
    cable, x = FemCable.from_config(CRS.cable, a, b, 61, 2600.0)
    fem = modal_analysis(cable, x).family("in-plane", 4)
    sc = SaggingCable.between(a, b, EA=EA, mu=MU, tension=float(cable.tensions(x).mean()))
    np.testing.assert_allclose(fem, sc.resonances(4, damping_ratio=1e-4), rtol=4e-3)


def test_resonances_rise_with_tension_and_errors() -> None:
    f = [SaggingCable(EA=EA, mu=MU, tension=T, length=7.35).resonances(4) for T in (2600.0, 4500.0, 7700.0)]
    assert np.all(np.diff(np.array(f), axis=0) > 0)
    with pytest.raises(ValueError, match="tension must be > 0"):
        SaggingCable(EA=EA, mu=MU, tension=0.0, length=7.35)
    sc = SaggingCable(EA=EA, mu=MU, tension=2600.0, length=7.35)
    with pytest.raises(ValueError, match="component"):
        sc.resonances(2, component="xy")
    with pytest.raises(ValueError, match="damping_ratio"):
        sc.resonances(2, damping_ratio=0.0)
    with pytest.raises(ValueError, match="omega must be finite and > 0"):
        sc.stiffness(np.array([0.0]))
