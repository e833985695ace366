"""Tests for cdpr.cables.damping: the logarithmic decrement (4.2)-(4.7) on synthetic and simulated decays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr.cables.damping import log_decrement, log_decrement_from_zeta, zeta_from_log_decrement
from cdpr.cables.fem import FemCable
from cdpr.cables.modal import modal_analysis


@pytest.mark.parametrize("zeta", [0.0, 0.0028, 0.05, 0.3])
def test_4_2_inverts_the_decrement(zeta: float) -> None:
    nu = log_decrement_from_zeta(zeta)
    assert zeta_from_log_decrement(nu) == pytest.approx(zeta, abs=1e-15)
    with pytest.raises(ValueError, match="nu"):
        zeta_from_log_decrement(-1.0)


@pytest.mark.parametrize("zeta", [0.0028, 0.0044, 0.0095, 0.05])
def test_recovers_zeta_of_a_synthetic_decay(zeta: float) -> None:
    dt = 1e-3
    t = np.arange(0, 20.0, dt)
    w = 2 * math.pi * 5.2
    x = 2.0 + np.exp(-zeta * w * t) * np.cos(w * math.sqrt(1 - zeta**2) * t + 0.4)
    est = log_decrement(x, dt)
    assert est.zeta == pytest.approx(zeta, rel=0.01)
    assert est.frequency_hz == pytest.approx(5.2 * math.sqrt(1 - zeta**2), rel=0.005)
    # with a second, faster-decaying mode and noise, the band-pass isolates the first
    rng = np.random.default_rng(3)
    y = x + 0.4 * np.exp(-3 * zeta * w * t) * np.cos(3.1 * w * t) + 2e-3 * rng.standard_normal(t.size)
    assert log_decrement(y, dt, band=(3.5, 7.0)).zeta == pytest.approx(zeta, rel=0.03)


def test_errors_name_the_problem() -> None:
    with pytest.raises(ValueError, match="dt"):
        log_decrement(np.ones(100), 0.0)
    with pytest.raises(ValueError, match="peaks"):
        log_decrement(np.sin(np.linspace(0, 6, 500)), 0.01)
    with pytest.raises(ValueError, match="band"):
        log_decrement(np.ones(100), 0.01, band=(10.0, 80.0))
    with pytest.raises(ValueError, match="signal"):
        log_decrement(np.array([1.0, np.nan] * 20), 0.01)


def test_recovers_the_damping_put_into_the_fem_cable() -> None:
    a, b = np.array([0.0, 0.0, 3.0]), np.array([6.0, 0.0, 0.5])
    cable, x = FemCable.for_tension(a, b, 14, 3000.0, EA=9e6, mu=0.8)
    cable = cable.with_modal_damping([0.006, 0.004, 0.0028], x)
    modes = modal_analysis(cable, x)
    f_ip = modes.fundamental("in-plane")
    x0 = x.copy()
    x0[1:-1] += (
        0.02
        * modes.shapes[[lab == "in-plane" for lab in modes.labels].index(True)]
        / np.abs(modes.shapes[0]).max()
    )
    tr = cable.simulate(x0, np.zeros_like(x), 12.0, 1e-3, record_every=2)
    z = (tr.x[:, 5] - x[5]) @ cable.frame[2]
    est = log_decrement(z, 2e-3, band=(0.8 * f_ip, 1.2 * f_ip))
    assert est.zeta == pytest.approx(0.0028, rel=0.03)
    assert est.frequency_hz == pytest.approx(f_ip, rel=0.01)
