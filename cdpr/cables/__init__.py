"""Cable models: finite elements, modal analysis, dynamic stiffness, damping, port-Hamiltonian cable.

Thesis §2.2.2 (cable dynamics), §3.5 (port-Hamiltonian cable, damping injection,
winding) and §4.1 (the cable experiments of the Cablerobot Simulator).

========================  ==========================================================
:mod:`~cdpr.cables.fem`    lumped-mass cable (2.33)--(2.36), static sag, energy-consistent
                           implicit time stepping, the cable frame (3.68)--(3.70)
:mod:`~cdpr.cables.modal`  eigenfrequencies and mode shapes with fixed ends (4.9)--(4.16)
:mod:`~cdpr.cables.dsm`    dynamic stiffness matrix (2.46)--(2.49), Irvine's lambda^2,
                           validity (2.50), resonances
:mod:`~cdpr.cables.damping`  logarithmic-decrement damping ratios (4.2)--(4.7)
:mod:`~cdpr.cables.port_hamiltonian`  the cable in port-Hamiltonian form (3.63)--(3.86),
                           damping injection (3.88)/(3.95), winding (3.115)--(3.118)
========================  ==========================================================

Pure numpy/scipy (and numba for the time-stepping kernel); SI units, ``K_W`` unless a
name says ``K_C``.
"""

from cdpr.cables.damping import DecayEstimate, log_decrement, zeta_from_log_decrement
from cdpr.cables.dsm import DsmValidity, SaggingCable, irvine_symmetric_roots
from cdpr.cables.fem import (
    CableEnergy,
    FemCable,
    FemStepper,
    FemTrajectory,
    StepLoad,
    StepResult,
    cable_frame,
)
from cdpr.cables.modal import Modes, modal_analysis
from cdpr.cables.port_hamiltonian import (
    DampingInjection,
    PortHamiltonianCable,
    PowerBalance,
    WindingCable,
)

__all__ = [
    "CableEnergy",
    "DampingInjection",
    "DecayEstimate",
    "DsmValidity",
    "FemCable",
    "FemStepper",
    "FemTrajectory",
    "Modes",
    "PortHamiltonianCable",
    "PowerBalance",
    "SaggingCable",
    "StepLoad",
    "StepResult",
    "WindingCable",
    "cable_frame",
    "irvine_symmetric_roots",
    "log_decrement",
    "modal_analysis",
    "zeta_from_log_decrement",
]
