"""Compiled kernels of the lumped-mass cable: the energy-consistent implicit step.

Private to :mod:`cdpr.cables`; the public entry points are :class:`cdpr.cables.fem.FemCable`
and :mod:`cdpr.cables.port_hamiltonian`.  Everything here works on plain arrays in SI
units and the world frame ``K_W``:

``x0, v0`` (n, 3)
    node positions (m) and velocities (m/s) at the step start, nodes ``0 .. n-1``;
``free`` (n,)
    1 for a node that moves with the dynamics, 0 for a node whose motion is prescribed
    (its end-of-step position is given in ``x1``);
``rest0, rest1`` (n-1,)
    unstretched segment lengths (m) at the step start and end (they differ only while a
    winch changes the free length);
``par``
    ``[EA (N), slack (0/1), c_axial (N s), h (s), tol (m), g_x, g_y, g_z (m/s^2)]``.

The step is the *discrete-gradient* (energy-momentum) midpoint rule of Gonzalez,
"Time integration and discrete Hamiltonian systems", J. Nonlinear Sci. 6 (1996), and
Simo & Tarnow, "The discrete energy-momentum method", ZAMP 43 (1992)::

    x1 - x0 = h (v0 + v1) / 2
    M (v1 - v0) / h = -grad_bar V(x0, x1) - D v_mid - K_fb v_mid + M g + f_mid

``grad_bar V`` is a discrete gradient: ``V(x1) - V(x0) = grad_bar V . (x1 - x0)`` holds
exactly, so the discrete energy balance ``H1 - H0 = -dissipation + supplied work`` holds to
the Newton tolerance, whatever the step (the scheme is A-stable and conserves the
Hamiltonian of the undamped cable; Radau/BDF would add numerical dissipation, Newmark's
trapezoidal rule is not energy-exact for the geometrically non-linear spring).  For an
axial spring ``phi(l) = EA/(2L) (l - L)^2`` the discrete gradient is the mean tension
``Q = (phi(l1) - phi(l0)) / (l1 - l0)`` times the midpoint direction ``(d0 + d1)/(l0 + l1)``.

Newton's method solves the step; the Jacobian is block tridiagonal (3 x 3 blocks, one
block row per node), solved by the block Thomas algorithm written out below because the
whole loop runs compiled (scipy's banded solvers cannot be called from numba).  An
optional winch ("drum") adds one scalar unknown, the drum angle, coupled to segment 0;
its column and row border the tridiagonal system and are eliminated by a Schur complement.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from cdpr.types import FloatArray

# indices into ``par``
P_EA, P_SLACK, P_CAX, P_H, P_TOL, P_G = 0, 1, 2, 3, 4, 5
N_PAR = 8
# indices into ``drum``: [active, J (kg m^2), r (m), Lc (m), theta0 (rad), omega0 (rad/s),
# tau (N m, held over the step), c_theta (N m s)]; segment 0 then has rest Lc - r theta
D_ON, D_J, D_R, D_LC, D_TH, D_OM, D_TAU, D_C = 0, 1, 2, 3, 4, 5, 6, 7
N_DRUM = 8
# indices into ``stats``
S_IT, S_DINT, S_DCTRL, S_WEXT, S_WSUP, S_WMOT, S_DDRUM, S_WLEN, S_OK = 0, 1, 2, 3, 4, 5, 6, 7, 8
N_STATS = 9
MAXIT = 30


@numba.njit(cache=True)
def _inv3(A: FloatArray, out: FloatArray) -> None:
    a, b, c = A[0, 0], A[0, 1], A[0, 2]
    d, e, f = A[1, 0], A[1, 1], A[1, 2]
    g, hh, i = A[2, 0], A[2, 1], A[2, 2]
    c00 = e * i - f * hh
    c01 = -(d * i - f * g)
    c02 = d * hh - e * g
    inv = 1.0 / (a * c00 + b * c01 + c * c02)
    out[0, 0] = c00 * inv
    out[1, 0] = c01 * inv
    out[2, 0] = c02 * inv
    out[0, 1] = -(b * i - c * hh) * inv
    out[1, 1] = (a * i - c * g) * inv
    out[2, 1] = -(a * hh - b * g) * inv
    out[0, 2] = (b * f - c * e) * inv
    out[1, 2] = -(a * f - c * d) * inv
    out[2, 2] = (a * e - b * d) * inv


@numba.njit(cache=True)
def _btd_factor(D: FloatArray, U: FloatArray, L: FloatArray, Minv: FloatArray, Cp: FloatArray) -> None:
    """Block LU of the block-tridiagonal matrix (diagonal D, upper U, lower L (row i+1, col i))."""
    n = D.shape[0]
    M = np.empty((3, 3))
    for i in range(n):
        for p in range(3):
            for q in range(3):
                s = D[i, p, q]
                if i > 0:
                    for k in range(3):
                        s -= L[i - 1, p, k] * Cp[i - 1, k, q]
                M[p, q] = s
        _inv3(M, Minv[i])
        if i < n - 1:
            for p in range(3):
                for q in range(3):
                    s = 0.0
                    for k in range(3):
                        s += Minv[i, p, k] * U[i, k, q]
                    Cp[i, p, q] = s


@numba.njit(cache=True)
def _btd_solve(L: FloatArray, Minv: FloatArray, Cp: FloatArray, r: FloatArray, out: FloatArray) -> None:
    n = r.shape[0]
    dp = np.empty((n, 3))
    t = np.empty(3)
    for i in range(n):
        for p in range(3):
            s = r[i, p]
            if i > 0:
                for k in range(3):
                    s -= L[i - 1, p, k] * dp[i - 1, k]
            t[p] = s
        for p in range(3):
            dp[i, p] = Minv[i, p, 0] * t[0] + Minv[i, p, 1] * t[1] + Minv[i, p, 2] * t[2]
    for p in range(3):
        out[n - 1, p] = dp[n - 1, p]
    for i in range(n - 2, -1, -1):
        for p in range(3):
            out[i, p] = dp[i, p] - (
                Cp[i, p, 0] * out[i + 1, 0] + Cp[i, p, 1] * out[i + 1, 1] + Cp[i, p, 2] * out[i + 1, 2]
            )


@numba.njit(cache=True)
def spring_energy(l: float, L: float, EA: float, slack: bool) -> float:
    """Strain energy (J) of a segment of rest length ``L`` (m) stretched to ``l`` (m)."""
    s = l - L
    if slack and s < 0.0:
        return 0.0
    return 0.5 * EA * s * s / L


@numba.njit(cache=True)
def _quotient(l0: float, l1: float, L: float, EA: float, slack: bool) -> tuple[float, float]:
    """Mean tension ``Q = (phi(l1) - phi(l0)) / (l1 - l0)`` (N) and ``dQ/dl1`` (N/m)."""
    k = EA / L
    if (not slack) or (l0 >= L and l1 >= L):
        return k * (0.5 * (l0 + l1) - L), 0.5 * k
    if l0 <= L and l1 <= L:
        return 0.0, 0.0
    dl = l1 - l0
    p0 = spring_energy(l0, L, EA, slack)
    p1 = spring_energy(l1, L, EA, slack)
    t1 = k * max(l1 - L, 0.0)
    return (p1 - p0) / dl, (t1 * dl - (p1 - p0)) / (dl * dl)


@numba.njit(cache=True)
def _rest_quotient(l0: float, l1: float, L0: float, L1: float, EA: float, slack: bool) -> float:
    """``dV/dL`` averaged over the step (N): the symmetrised Itoh--Abe quotient in the rest length."""
    if (not slack) or (min(l0, l1) >= max(L0, L1)):
        return 0.5 * EA * (1.0 - (l0 * l0 + l1 * l1) / (2.0 * L0 * L1))
    dL = L1 - L0
    if abs(dL) < 1e-14 * L0:
        Lm = 0.5 * (L0 + L1)
        q = 0.0
        for l in (l0, l1):
            if l >= Lm:
                q += 0.5 * 0.5 * EA * (1.0 - l * l / (Lm * Lm))
        return q
    a = spring_energy(l1, L1, EA, slack) - spring_energy(l1, L0, EA, slack)
    b = spring_energy(l0, L1, EA, slack) - spring_energy(l0, L0, EA, slack)
    return 0.5 * (a + b) / dL


@numba.njit(cache=True)
def _assemble(
    x0: FloatArray,
    v0: FloatArray,
    x1: FloatArray,
    free: FloatArray,
    m: FloatArray,
    rest0: FloatArray,
    rest1: FloatArray,
    par: FloatArray,
    C: FloatArray,
    wA: FloatArray,
    wB: FloatArray,
    fmid: FloatArray,
    Kfb: FloatArray,
    drum: FloatArray,
    th1: float,
    r: FloatArray,
    G: FloatArray,
    D: FloatArray,
    U: FloatArray,
    Lo: FloatArray,
    bcol: FloatArray,
    crow: FloatArray,
    rth: FloatArray,
    stats: FloatArray,
    energy: bool,
) -> None:
    """Residual ``r`` (n, 3), Jacobian blocks and the support forces ``G`` of the step.

    ``G[j]`` is ``grad_bar V + dPhi/dv`` at node ``j`` (N): for a prescribed node, the force the
    support exerts on the cable.  With ``energy`` the dissipated energies and works of the
    step are written to ``stats``.
    """
    n = x0.shape[0]
    EA = par[P_EA]
    slack = par[P_SLACK] > 0.5
    cax = par[P_CAX]
    h = par[P_H]
    has_drum = drum[D_ON] > 0.5
    r[:] = 0.0
    G[:] = 0.0
    D[:] = 0.0
    U[:] = 0.0
    Lo[:] = 0.0
    bcol[:] = 0.0
    crow[:] = 0.0
    rth[0] = 0.0
    rth[1] = 0.0
    dint = 0.0
    wlen = 0.0
    QL0 = 0.0
    Js = np.empty((3, 3))
    d0 = np.empty(3)
    d1 = np.empty(3)
    u = np.empty(3)
    e1 = np.empty(3)
    g = np.empty(3)
    em = np.empty(3)
    # --- segments: discrete gradient of the strain energy and the axial dashpots
    for s in range(n - 1):
        for p in range(3):
            d0[p] = x0[s + 1, p] - x0[s, p]
            d1[p] = x1[s + 1, p] - x1[s, p]
        l0 = math.sqrt(d0[0] * d0[0] + d0[1] * d0[1] + d0[2] * d0[2])
        l1 = math.sqrt(d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2])
        L0 = rest0[s]
        L1 = rest1[s]
        if has_drum and s == 0:
            L0 = drum[D_LC] - drum[D_R] * drum[D_TH]
            L1 = drum[D_LC] - drum[D_R] * th1
        if L0 == L1:
            Q, dQ = _quotient(l0, l1, L0, EA, slack)
            if has_drum and s == 0:  # the drum still feels dV/dL when it does not turn
                QL0 = _rest_quotient(l0, l1, L0, L1, EA, slack)
        else:
            Qa, dQa = _quotient(l0, l1, L0, EA, slack)
            Qb, dQb = _quotient(l0, l1, L1, EA, slack)
            Q, dQ = 0.5 * (Qa + Qb), 0.5 * (dQa + dQb)
            QL = _rest_quotient(l0, l1, L0, L1, EA, slack)
            if has_drum and s == 0:
                QL0 = QL
            else:
                wlen += QL * (L1 - L0)
        S = l0 + l1
        for p in range(3):
            u[p] = d0[p] + d1[p]
            e1[p] = d1[p] / l1
            g[p] = Q * u[p] / S
        # d g / d d1 = (u/S) dQ e1^T + Q (I/S - u e1^T / S^2)
        a1 = dQ / S - Q / (S * S)
        for p in range(3):
            for q in range(3):
                Js[p, q] = a1 * u[p] * e1[q]
            Js[p, p] += Q / S
        # axial dashpot on the strain rate at the midpoint (Rayleigh function c Lbar eps_dot^2 / 2):
        # eps_dot = (e.d_dot - lambda L_dot) / Lbar, lambda = l/L; force c eps_dot e on d and
        # -c eps_dot lambda on L (the winch's share); dissipation c Lbar eps_dot^2 exactly
        fL = 0.0
        cl = 0.0
        Lbar = 0.5 * (L0 + L1)
        if cax > 0.0:
            lm = 0.5 * math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
            lam = lm / Lbar
            rate = 0.0
            for p in range(3):
                em[p] = 0.5 * u[p] / lm
                rate += em[p] * (d1[p] - d0[p])
            erate = (rate - lam * (L1 - L0)) / (h * Lbar)
            cl = cax / (h * Lbar)
            for p in range(3):
                g[p] += cax * erate * em[p]
                for q in range(3):
                    Js[p, q] += cl * em[p] * em[q]
            dint += h * cax * erate * erate * Lbar
            fL = -cax * erate * lam
            if not (has_drum and s == 0):
                wlen += fL * (L1 - L0)
        for p in range(3):
            r[s + 1, p] += g[p]
            r[s, p] -= g[p]
            G[s + 1, p] += g[p]
            G[s, p] -= g[p]
            for q in range(3):
                D[s + 1, p, q] += Js[p, q]
                D[s, p, q] += Js[p, q]
                U[s, p, q] -= Js[p, q]
                Lo[s, p, q] -= Js[p, q]
        if has_drum and s == 0:
            # border of the drum angle: segment 0 has rest Lc - r theta
            rd = drum[D_R]
            # derivatives of the mean tension and of dV/dL in l1 and L1 (the Jacobian only
            # steers Newton; the residual is exact): analytic while taut, else differences
            if min(l0, l1) >= max(L0, L1) or not slack:
                dQl_dL1 = -0.5 * EA * 0.5 * (l0 + l1) / (L1 * L1)
                dQL_dl1 = -0.5 * EA * l1 / (L0 * L1)
                dQL_dL1 = 0.5 * EA * (l0 * l0 + l1 * l1) / (2.0 * L0 * L1 * L1)
            else:
                eL = 1e-7 * L1
                qa, _ = _quotient(l0, l1, L1 + eL, EA, slack)
                qb, _ = _quotient(l0, l1, L1 - eL, EA, slack)
                dQl_dL1 = 0.5 * (qa - qb) / (2.0 * eL)
                dQL_dl1 = (_rest_quotient(l0, l1 + eL, L0, L1, EA, slack)
                           - _rest_quotient(l0, l1 - eL, L0, L1, EA, slack)) / (2.0 * eL)  # fmt: skip
                dQL_dL1 = (_rest_quotient(l0, l1, L0, L1 + eL, EA, slack)
                           - _rest_quotient(l0, l1, L0, L1 - eL, EA, slack)) / (2.0 * eL)  # fmt: skip
            for p in range(3):
                bcol[1, p] += u[p] / S * dQl_dL1 * (-rd)
                crow[1, p] += -rd * dQL_dl1 * e1[p]
            J = drum[D_J]
            om0 = drum[D_OM]
            dth = th1 - drum[D_TH]
            om1 = 2.0 * dth / h - om0
            rth[0] = J * (om1 - om0) / h - drum[D_TAU] - rd * QL0 + drum[D_C] * dth / h - rd * fL
            rth[1] = 2.0 * J / (h * h) + drum[D_C] / h + rd * rd * dQL_dL1
            if cax > 0.0:
                lam = 0.5 * S / Lbar
                rth[1] += cl * lam * lam * rd * rd
                for p in range(3):
                    bcol[1, p] += cl * em[p] * lam * rd
                    crow[1, p] += cl * em[p] * lam * rd
    # --- nodes: inertia, damping relative to the prescribed ends, feedback, gravity, loads
    vA = np.empty(3)
    vB = np.empty(3)
    vm = np.empty(3)
    vr = np.empty(3)
    for p in range(3):
        vA[p] = (x1[0, p] - x0[0, p]) / h
        vB[p] = (x1[n - 1, p] - x0[n - 1, p]) / h
    dctrl = 0.0
    wext = 0.0
    for j in range(n):
        if free[j] < 0.5:
            continue
        for p in range(3):
            vm[p] = (x1[j, p] - x0[j, p]) / h
            vr[p] = vm[p] - wA[j] * vA[p] - wB[j] * vB[p]
        for p in range(3):
            fd = 0.0
            fk = 0.0
            for q in range(3):
                fd += m[j] * C[p, q] * vr[q]
                fk += Kfb[j, p, q] * vm[q]
                D[j, p, q] += m[j] * C[p, q] / h + Kfb[j, p, q] / h
            D[j, p, p] += 2.0 * m[j] / (h * h)
            r[j, p] += m[j] * (2.0 * vm[p] - 2.0 * v0[j, p]) / h + fd + fk - m[j] * par[P_G + p] - fmid[j, p]
            G[j, p] += fd
            G[0, p] -= wA[j] * fd
            G[n - 1, p] -= wB[j] * fd
            if energy:
                dint += h * vr[p] * fd
                dctrl += h * vm[p] * fk
                wext += fmid[j, p] * (x1[j, p] - x0[j, p])
    # prescribed nodes: identity rows, no coupling
    for j in range(n):
        if free[j] < 0.5:
            for p in range(3):
                r[j, p] = 0.0
                bcol[j, p] = 0.0
                crow[j, p] = 0.0
                for q in range(3):
                    D[j, p, q] = 1.0 if p == q else 0.0
                    if j < n - 1:
                        U[j, p, q] = 0.0
                    if j > 0:
                        Lo[j - 1, p, q] = 0.0
    # a prescribed node's column: its position is known, so clear the coupling into free rows
    for j in range(n):
        if free[j] < 0.5:
            if j > 0:
                for p in range(3):
                    for q in range(3):
                        U[j - 1, p, q] = 0.0
            if j < n - 1:
                for p in range(3):
                    for q in range(3):
                        Lo[j, p, q] = 0.0
    if energy:
        wsup = 0.0
        for j in range(n):
            if free[j] < 0.5:
                for p in range(3):
                    wsup += G[j, p] * (x1[j, p] - x0[j, p])
        stats[S_DINT] = dint
        stats[S_DCTRL] = dctrl
        stats[S_WEXT] = wext
        stats[S_WSUP] = wsup
        stats[S_WLEN] = wlen
        if has_drum:
            dth = th1 - drum[D_TH]
            stats[S_WMOT] = drum[D_TAU] * dth
            stats[S_DDRUM] = drum[D_C] * dth * dth / h
        else:
            stats[S_WMOT] = 0.0
            stats[S_DDRUM] = 0.0


@numba.njit(cache=True)
def dg_step(
    x0: FloatArray,
    v0: FloatArray,
    x1: FloatArray,
    v1: FloatArray,
    free: FloatArray,
    m: FloatArray,
    rest0: FloatArray,
    rest1: FloatArray,
    par: FloatArray,
    C: FloatArray,
    wA: FloatArray,
    wB: FloatArray,
    fmid: FloatArray,
    Kfb: FloatArray,
    drum: FloatArray,
    drum_out: FloatArray,
    sup: FloatArray,
    stats: FloatArray,
) -> None:
    """One discrete-gradient step; see the module docstring.

    On entry ``x1`` holds the end-of-step positions of the prescribed nodes (free rows are
    overwritten).  On exit ``x1, v1`` are the new positions and velocities (for prescribed
    nodes ``v1 = 2 (x1 - x0)/h - v0``, the velocity consistent with the midpoint rule),
    ``sup`` (n, 3) the forces the supports exert on the cable at the prescribed nodes
    (mid-step, N), ``drum_out = [theta1, omega1]`` and ``stats`` the energy terms (J).
    """
    n = x0.shape[0]
    h = par[P_H]
    tol = par[P_TOL]
    has_drum = drum[D_ON] > 0.5
    for j in range(n):
        if free[j] > 0.5:
            for p in range(3):
                x1[j, p] = x0[j, p] + h * v0[j, p]
    th1 = drum[D_TH] + h * drum[D_OM]
    r = np.empty((n, 3))
    G = np.empty((n, 3))
    D = np.empty((n, 3, 3))
    U = np.empty((max(n - 1, 1), 3, 3))
    Lo = np.empty((max(n - 1, 1), 3, 3))
    bcol = np.empty((n, 3))
    crow = np.empty((n, 3))
    rth = np.empty(2)
    Minv = np.empty((n, 3, 3))
    Cp = np.empty((n, 3, 3))
    dx = np.empty((n, 3))
    dy = np.empty((n, 3))
    ok = 0.0
    iters = 0
    for _it in range(MAXIT):
        iters += 1
        _assemble(x0, v0, x1, free, m, rest0, rest1, par, C, wA, wB, fmid, Kfb, drum, th1,
                  r, G, D, U, Lo, bcol, crow, rth, stats, False)  # fmt: skip
        _btd_factor(D, U, Lo, Minv, Cp)
        _btd_solve(Lo, Minv, Cp, r, dx)
        dth = 0.0
        if has_drum:
            _btd_solve(Lo, Minv, Cp, bcol, dy)
            cy = 0.0
            cx = 0.0
            for j in range(n):
                for p in range(3):
                    cy += crow[j, p] * dy[j, p]
                    cx += crow[j, p] * dx[j, p]
            dth = (rth[0] - cx) / (rth[1] - cy)
            for j in range(n):
                for p in range(3):
                    dx[j, p] -= dy[j, p] * dth
        step = 0.0
        for j in range(n):
            if free[j] > 0.5:
                for p in range(3):
                    x1[j, p] -= dx[j, p]
                    step = max(step, abs(dx[j, p]))
        th1 -= dth
        if has_drum:
            step = max(step, abs(dth) * drum[D_R])
        if step <= tol:
            ok = 1.0
            break
    _assemble(x0, v0, x1, free, m, rest0, rest1, par, C, wA, wB, fmid, Kfb, drum, th1,
              r, G, D, U, Lo, bcol, crow, rth, stats, True)  # fmt: skip
    for j in range(n):
        for p in range(3):
            v1[j, p] = 2.0 * (x1[j, p] - x0[j, p]) / h - v0[j, p]
            sup[j, p] = G[j, p] if free[j] < 0.5 else 0.0
    drum_out[0] = th1
    drum_out[1] = 2.0 * (th1 - drum[D_TH]) / h - drum[D_OM] if has_drum else drum[D_OM]
    stats[S_IT] = iters
    stats[S_OK] = ok


@numba.njit(cache=True)
def cable_energy(
    x: FloatArray, v: FloatArray, free: FloatArray, m: FloatArray, rest: FloatArray, par: FloatArray
) -> tuple[float, float, float]:
    """Kinetic, strain and gravitational energy (J) of the free nodes and all segments.

    The gravitational potential is ``-sum m_j g . x_j`` over the free nodes (zero at the
    world origin).
    """
    n = x.shape[0]
    EA = par[P_EA]
    slack = par[P_SLACK] > 0.5
    kin = 0.0
    grav = 0.0
    for j in range(n):
        if free[j] > 0.5:
            kin += 0.5 * m[j] * (v[j, 0] ** 2 + v[j, 1] ** 2 + v[j, 2] ** 2)
            grav -= m[j] * (par[P_G] * x[j, 0] + par[P_G + 1] * x[j, 1] + par[P_G + 2] * x[j, 2])
    el = 0.0
    for s in range(n - 1):
        d = x[s + 1] - x[s]
        el += spring_energy(math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2), rest[s], EA, slack)
    return kin, el, grav


@numba.njit(cache=True)
def dg_run(
    x: FloatArray,
    v: FloatArray,
    free: FloatArray,
    m: FloatArray,
    rest: FloatArray,
    par: FloatArray,
    C: FloatArray,
    wA: FloatArray,
    wB: FloatArray,
    Kfb: FloatArray,
    ends: FloatArray,
    f_node: FloatArray,
    f_vec: FloatArray,
    f_on: FloatArray,
    f_off: FloatArray,
    t0: float,
    stride: int,
    rec_x: FloatArray,
    rec_v: FloatArray,
    rec_e: FloatArray,
) -> int:
    """Run ``ends.shape[0] - 1`` steps of :func:`dg_step` without a drum; record every ``stride``.

    ``ends`` (N+1, 2, 3) are the positions of nodes 0 and n-1 at the step boundaries (used
    where those nodes are prescribed).  External step loads: force ``f_vec[k]`` (N, K_W) on
    node ``f_node[k]`` for ``f_on[k] <= t < f_off[k]``, averaged over each step.
    ``rec_e[i]`` = ``[t, kinetic, strain, gravity, dissipated, control dissipated, external
    work, support work, Newton iterations]`` cumulated from the start.  ``x, v`` are
    advanced in place.  Returns the number of steps whose Newton iteration did not
    converge (0 on success).
    """
    n = x.shape[0]
    nsteps = ends.shape[0] - 1
    h = par[P_H]
    x1 = np.empty((n, 3))
    v1 = np.empty((n, 3))
    fmid = np.zeros((n, 3))
    drum = np.zeros(N_DRUM)
    drum_out = np.zeros(2)
    sup = np.zeros((n, 3))
    stats = np.zeros(N_STATS)
    acc = np.zeros(5)
    bad = 0
    irec = 0
    for k in range(nsteps + 1):
        if k % stride == 0 and irec < rec_x.shape[0]:
            kin, el, gr = cable_energy(x, v, free, m, rest, par)
            rec_x[irec] = x
            rec_v[irec] = v
            rec_e[irec, 0] = t0 + k * h
            rec_e[irec, 1] = kin
            rec_e[irec, 2] = el
            rec_e[irec, 3] = gr
            for q in range(5):
                rec_e[irec, 4 + q] = acc[q]
            irec += 1
        if k == nsteps:
            break
        ta = t0 + k * h
        tb = ta + h
        fmid[:] = 0.0
        for e in range(f_node.shape[0]):
            j = int(f_node[e])
            wa = 1.0 if (ta >= f_on[e] and ta < f_off[e]) else 0.0
            wb = 1.0 if (tb >= f_on[e] and tb < f_off[e]) else 0.0
            for p in range(3):
                fmid[j, p] += 0.5 * (wa + wb) * f_vec[e, p]
        x1[:] = x
        if free[0] < 0.5:
            x1[0] = ends[k + 1, 0]
        if free[n - 1] < 0.5:
            x1[n - 1] = ends[k + 1, 1]
        dg_step(x, v, x1, v1, free, m, rest, rest, par, C, wA, wB, fmid, Kfb, drum, drum_out, sup, stats)
        if stats[S_OK] < 0.5:
            bad += 1
        acc[0] += stats[S_DINT]
        acc[1] += stats[S_DCTRL]
        acc[2] += stats[S_WEXT]
        acc[3] += stats[S_WSUP]
        acc[4] += stats[S_IT]
        x[:] = x1
        v[:] = v1
    return bad
