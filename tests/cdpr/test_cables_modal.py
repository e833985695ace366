"""Tests for cdpr.cables.modal: the fixed-end eigenproblem (4.9)-(4.16) and the mode labels."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr.cables.fem import FemCable
from cdpr.cables.modal import LABELS, modal_analysis
from cdpr.config import load_robot

CRS = load_robot("crs_cable")


@pytest.fixture(scope="module")
def cable_modes():  # noqa: ANN201
    cable, x = FemCable.from_config(CRS.cable, CRS.a[0], CRS.b[0], 12, 2600.0)
    return cable, x, modal_analysis(cable, x)


def test_mode_shapes_diagonalise_mass_and_stiffness_4_12_4_13(cable_modes) -> None:  # noqa: ANN001
    cable, x, modes = cable_modes
    psi = modes.shapes.reshape(modes.shapes.shape[0], -1).T  # (3(n-2), k)
    M = np.diag(np.repeat(cable.masses[1:-1], 3))
    K = cable.tangent_stiffness(x)
    np.testing.assert_allclose(psi.T @ M @ psi, np.eye(psi.shape[1]), atol=1e-9)
    np.testing.assert_allclose(psi.T @ K @ psi, np.diag(modes.omega**2), atol=1e-6 * modes.omega.max() ** 2)
    assert np.all(np.diff(modes.omega) >= 0)


def test_every_family_has_one_mode_per_free_point(cable_modes) -> None:  # noqa: ANN001
    cable, _, modes = cable_modes
    for lab in LABELS:
        assert len(modes.family(lab)) == cable.n - 2
    # out-of-plane modes move only along x_C; the sag couples in-plane and longitudinal a little
    oop = np.array([lab == "out-of-plane" for lab in modes.labels])
    np.testing.assert_allclose(modes.fractions[oop, 0], 1.0, atol=1e-9)
    ip = np.array([lab == "in-plane" for lab in modes.labels])
    assert np.all(modes.fractions[ip, 2] > 0.99)
    # the sag raises the first (symmetric) in-plane mode above the out-of-plane one (Irvine)
    assert modes.fundamental("in-plane") > 1.03 * modes.fundamental("out-of-plane")
    # the antisymmetric in-plane mode is not raised
    assert modes.family("in-plane", 2)[1] == pytest.approx(modes.family("out-of-plane", 2)[1], rel=1e-3)
    # the shapes in K_C are those in K_W rotated
    np.testing.assert_allclose(modes.shapes_cable, modes.shapes @ cable.frame.T)


def test_modal_errors(cable_modes) -> None:  # noqa: ANN001
    cable, x, modes = cable_modes
    with pytest.raises(ValueError, match="label must be one of"):
        modes.family("lateral")
    few = modal_analysis(cable, x, count=3)
    assert few.omega.shape == (3,)
    with pytest.raises(ValueError, match="no longitudinal mode"):
        few.fundamental("longitudinal")
    with pytest.raises(ValueError, match="count"):
        modal_analysis(cable, x, count=0)
