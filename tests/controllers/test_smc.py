"""Sliding-mode controllers (controllers.smc): ASTSMC (3.30)-(3.35) and classical SMC (2.58).

Every closed loop runs on the nominal platform model ``cdpr.dynamics.platform_rhs`` of the
``thesis_sim`` robot (50 kg, inertia diag 50 kg m^2, Table 3.2), integrated with
fixed-step RK4 at 1 kHz while the controller output is held (zero-order hold).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import pytest

from cdpr.config import load_robot
from cdpr.dynamics import PlatformParams, _rhs, platform_rhs
from cdpr.rotations import world_rates_to_euler_rates, world_rates_to_euler_rates_dot
from controllers.smc import (
    OMEGA_THESIS,
    AdaptiveSuperTwisting,
    ASTSMCGains,
    ClassicalSMC,
    SMCGains,
    tracking_errors,
)

ROBOT = load_robot("thesis_sim")
NOMINAL = PlatformParams.from_robot(ROBOT, nominal=True)
DT = 1e-3
HOME = np.array([0.0, 0.0, 5.0, 0.0, 0.0, 0.0])  # centre of the 10 m frame
WEIGHT = NOMINAL.platform.mass * NOMINAL.g  # 490.5 N
# initial error: 2 cm on every translation, 2 deg on every angle (mixed signs)
OFFSET = np.array([0.02, -0.02, 0.02, math.radians(2), -math.radians(2), math.radians(2)])


@dataclass
class Run:
    t: np.ndarray  # (n,) s, the sample instants
    x: np.ndarray  # (n, 12) state at t (what the controller saw)
    z1d: np.ndarray  # (n, 6) reference at t
    sigma: np.ndarray  # (n, 6)
    lambda1: np.ndarray  # (n, 6)
    mu: np.ndarray  # (n, 6)
    wrench: np.ndarray  # (n, 6)
    feedforward: np.ndarray  # (n, 6)

    @property
    def e(self) -> np.ndarray:
        return self.z1d - self.x[:, :6]


def hold(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return HOME, np.zeros(6), np.zeros(6)


def simulate(ctrl, duration, x0, reference=hold, disturbance=None, apply="wrench", plant=NOMINAL) -> Run:
    """Closed loop: controller at 1 kHz, ZOH wrench, RK4 on the platform model."""
    n = int(round(duration / DT))
    x = np.array(x0, dtype=float)
    rec: dict[str, list[np.ndarray]] = {k: [] for k in ("x", "z1d", "sigma", "lambda1", "mu", "wrench", "ff")}
    platform_rhs(0.0, x, np.zeros(6), plant)  # validate once; the loop uses the fast path
    for k in range(n):
        t = k * DT
        z1d, z2d, a_d = reference(t)
        out = ctrl.update(x, z1d, z2d, a_d, DT)
        u = out.wrench if apply == "wrench" else out.feedforward
        if disturbance is not None:
            u = u + disturbance(t)
        for key, val in (
            ("x", x),
            ("z1d", z1d),
            ("sigma", out.sigma),
            ("lambda1", out.lambda1),
            ("mu", out.mu),
            ("wrench", out.wrench),
            ("ff", out.feedforward),
        ):
            rec[key].append(np.array(val, dtype=float))
        k1 = _rhs(t, x, u, plant)
        k2 = _rhs(t, x + 0.5 * DT * k1, u, plant)
        k3 = _rhs(t, x + 0.5 * DT * k2, u, plant)
        k4 = _rhs(t, x + DT * k3, u, plant)
        x = x + DT / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    a = {k: np.array(v) for k, v in rec.items()}
    return Run(np.arange(n) * DT, a["x"], a["z1d"], a["sigma"], a["lambda1"], a["mu"], a["wrench"], a["ff"])


def start(offset=OFFSET) -> np.ndarray:
    x0 = np.zeros(12)
    x0[:6] = HOME + offset
    return x0


@pytest.fixture(scope="module")
def converge() -> Run:
    return simulate(AdaptiveSuperTwisting(NOMINAL), 1.5, start())


# --- sign convention -----------------------------------------------------------------------
def test_sign_convention_pushes_towards_the_reference():
    ctrl = AdaptiveSuperTwisting(NOMINAL)
    x = start(np.array([-0.01, 0.01, -0.01, -0.02, 0.02, -0.02]))  # the platform lags: e = -offset
    out = ctrl.update(x, HOME, np.zeros(6), np.zeros(6), DT)
    e, e_dot = tracking_errors(x, HOME, np.zeros(6))
    np.testing.assert_allclose(e, [0.01, -0.01, 0.01, 0.02, -0.02, 0.02])
    np.testing.assert_allclose(out.sigma, e_dot + ctrl.gains.lam * e)
    corr = out.wrench - out.feedforward
    assert np.all(np.sign(corr) == np.sign(e))  # the correction accelerates towards z1_d
    # the feed-forward at rest is the hover wrench: the cables carry the weight
    np.testing.assert_allclose(out.feedforward, [0, 0, WEIGHT, 0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(out.mu, 4 * out.lambda1 * DT)
    np.testing.assert_allclose(out.lambda2, 2 * 0.75 * out.lambda1)


def test_angle_error_is_wrapped():
    x = np.zeros(12)
    x[5] = math.pi - 0.01
    z1d = np.array([0, 0, 0, 0, 0, -math.pi + 0.01])
    e, _ = tracking_errors(x, z1d, np.zeros(6))
    assert e[5] == pytest.approx(0.02)


# --- ASTSMC: finite-time reaching of the band, convergence ----------------------------------
def test_astsmc_reaches_the_mu_band_in_finite_time_and_stays(converge: Run):
    r = converge
    lam1_min = ASTSMCGains().lambda1_min
    sigma0 = np.abs(r.sigma[0])
    np.testing.assert_allclose(sigma0[:3], 10 * 0.02, rtol=1e-9)  # Lambda e_0
    # bound: the |sigma|^(1/2) term alone reaches sigma = 0 in 2 |sigma_0|^(1/2) / Lambda1 (2.60);
    # the integral w has the sign of sigma while reaching and only speeds it up.
    t_bound = 2 * np.sqrt(sigma0) / lam1_min  # 0.089 s (x, y, z), 0.295 s (angles)
    in_band = np.abs(r.sigma) <= r.mu
    for i in range(6):
        outside = np.flatnonzero(~in_band[:, i])
        t_enter = r.t[outside[-1] + 1]  # from here on |sigma| <= mu for good
        assert t_enter < t_bound[i], (i, t_enter, t_bound[i])
    # measured: 0.042 s on the translations, 0.126 s on the angles
    assert np.all(r.t[np.argmax(in_band, axis=0)] < [0.06, 0.06, 0.06, 0.15, 0.15, 0.15])
    # the band is O(mu) = 4 Lambda1 T_e; after the transient sigma sits far inside it
    late = r.t >= 0.5
    assert np.all(np.abs(r.sigma[late]) <= 1e-3 * r.mu[late])  # measured 2.3e-5 m/s vs mu = 0.04


def test_astsmc_errors_converge_and_gains_return_to_the_floor(converge: Run):
    r = converge
    late = r.t >= 1.0
    e = r.e
    e_dot = -r.x[:, 6:]  # the reference is at rest and nu = 0 at the end
    assert np.abs(e[late, :3]).max() < 1e-5  # m (measured 9e-7)
    assert np.abs(e[late, 3:]).max() < 1e-5  # rad (measured 2.5e-6)
    assert np.abs(e_dot[late]).max() < 1e-4
    # the error decreases monotonically once on the surface (e_dot = -Lambda e)
    assert np.all(np.abs(e[-1]) < 1e-3 * np.abs(OFFSET))
    lam1_min = ASTSMCGains().lambda1_min
    # Lambda1 grew while |sigma| > mu during reaching, then came back to its floor
    assert np.all(r.lambda1.max(axis=0) > lam1_min + 0.5)  # measured +0.87 / +2.65
    np.testing.assert_allclose(r.lambda1[-1], lam1_min, atol=2 * DT * 1.0)  # floor + eta T_e
    assert np.all(r.lambda1 >= lam1_min)


# --- gain adaptation under disturbances (Shtessel, Taleb & Plestan 2012) ---------------------
def test_step_disturbance_raises_the_gains_which_then_come_back_down():
    def step(t: float) -> np.ndarray:  # half the platform weight pulling down, 1 s <= t < 2 s
        return np.array([0, 0, -0.5 * WEIGHT, 0, 0, 0]) if 1.0 <= t < 2.0 else np.zeros(6)

    r = simulate(AdaptiveSuperTwisting(NOMINAL), 3.0, start(np.zeros(6)), disturbance=step)
    lz, floor = r.lambda1[:, 2], ASTSMCGains().lambda1_min[2]
    before, on, off = r.t < 1.0, (r.t >= 1.0) & (r.t < 2.0), r.t >= 2.0
    assert np.all(lz[before] <= floor + 1.0 * DT + 1e-12)  # only the eta step at the floor
    assert lz[on].max() > floor + 2.0  # measured 13.2 (floor 10) at t = 1.16 s
    # the integral absorbs the constant disturbance, so the gain decreases again while it
    # still acts, and returns to the floor after the removal transient
    assert lz[(r.t >= 1.6) & (r.t < 2.0)].max() <= floor + 0.01
    assert lz[off].max() > floor + 2.0  # removing it is a step as well
    assert lz[r.t >= 2.6].max() <= floor + 0.01
    # the error stays small: the step is 4.9 m/s^2 on a 50 kg platform
    assert np.abs(r.e[:, 2]).max() < 0.01  # m (measured 6.9 mm)
    assert np.abs(r.e[r.t >= 2.8]).max() < 5e-5  # measured 1.7e-5
    assert np.abs(r.e[:, [0, 1, 3, 4, 5]]).max() < 1e-9  # other axes are untouched
    # sigma is back in its band shortly after each edge
    for edge in (1.0, 2.0):
        w = (r.t >= edge + 0.5) & (r.t < edge + 0.9)
        assert np.all(np.abs(r.sigma[w, 2]) <= r.mu[w, 2])


def test_time_varying_disturbance_keeps_the_gains_up_until_it_stops():
    def wave(t: float) -> np.ndarray:  # 2 Hz, half the weight: |d xi/dt| = 62 m/s^3 > Lambda2 = 15
        on = 0.5 <= t < 2.5
        return np.array([0, 0, -0.5 * WEIGHT * math.sin(4 * math.pi * (t - 0.5)), 0, 0, 0]) * on

    r = simulate(AdaptiveSuperTwisting(NOMINAL), 3.5, start(np.zeros(6)), disturbance=wave)
    lz, floor = r.lambda1[:, 2], ASTSMCGains().lambda1_min[2]
    late_on = (r.t >= 1.5) & (r.t < 2.5)
    assert lz[late_on].min() > floor + 2.0  # measured 12.4-15.1 while it acts
    assert r.e[late_on, 2].std() < 0.005  # m
    assert np.abs(r.e[:, 2]).max() < 0.015  # m (measured 11.7 mm)
    # while it acts the gain settles where sigma spends about half the time in the band
    frac = np.mean(np.abs(r.sigma[late_on, 2]) <= r.mu[late_on, 2])
    assert 0.3 < frac < 0.7
    # after it stops, the gain decreases at Omega = 21.2 /s down to the floor
    assert lz[r.t >= 3.0].max() <= floor + 0.01
    dec = np.diff(lz[(r.t >= 2.55) & (r.t < 2.65)])
    np.testing.assert_allclose(dec[dec < 0], -OMEGA_THESIS * DT, rtol=1e-9)
    assert np.abs(r.e[r.t >= 3.2, 2]).max() < 1e-4


# --- feed-forward -------------------------------------------------------------------------------
def sine_reference(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """0.3 m in x and 10 deg in yaw at 0.5 Hz around HOME."""
    w, ax, ay = math.pi, 0.3, math.radians(10)
    s, c = math.sin(w * t), math.cos(w * t)
    amp = np.array([ax, 0, 0, 0, 0, ay])
    return HOME + amp * s, amp * w * c, -amp * w * w * s


def test_feedforward_tracks_a_smooth_trajectory_on_the_exact_model():
    _, z2d0, _ = sine_reference(0.0)
    x0 = start(np.zeros(6))
    x0[6:] = z2d0  # on the trajectory (nu = 0: omega = Euler rates)
    # feed-forward alone, open loop: only the zero-order hold separates it from exact
    r_ff = simulate(AdaptiveSuperTwisting(NOMINAL), 2.0, x0, sine_reference, apply="feedforward")
    assert np.abs(r_ff.e[:, :3]).max() < 2e-3  # m; measured 1.3e-3 (ZOH drift, open loop)
    # with the ASTSMC closing the loop the error is at the discretisation level
    r = simulate(AdaptiveSuperTwisting(NOMINAL), 2.0, x0, sine_reference)
    assert np.abs(r.e[:, 0]).max() < 5e-6  # m (measured 8.4e-7)
    assert np.abs(r.e[:, 5]).max() < 1e-6  # rad (measured 1.2e-7)
    assert np.abs(r.e[:, [1, 2, 3, 4]]).max() < 1e-9
    # the SMC part is tiny against the feed-forward, which does the work
    corr = np.abs(r.wrench - r.feedforward).max(axis=0)
    assert np.all(corr < 1e-2 * np.abs(r.feedforward).max() + 1e-6)
    assert np.all(r.lambda1 <= ASTSMCGains().lambda1_min + 0.01)  # no adaptation needed


def test_feedforward_is_the_inverse_of_the_model():
    rng = np.random.default_rng(3)
    ctrl = AdaptiveSuperTwisting(NOMINAL)
    for _ in range(20):
        x = np.concatenate(
            [rng.uniform(-1, 1, 3) + HOME[:3], rng.uniform(-0.4, 0.4, 3), rng.normal(0, 0.5, 6)]
        )
        nu, omega = x[3:6], x[9:12]
        z2 = np.concatenate([x[6:9], world_rates_to_euler_rates(nu) @ omega])
        a_d = rng.normal(0, 2, 6)
        out = ctrl.update(x, x[:6], z2, a_d, DT)
        # z1_d = z1 and z2_d = z2: no error, so the wrench is exactly the feed-forward
        np.testing.assert_allclose(out.sigma, 0.0, atol=1e-12)
        np.testing.assert_allclose(out.wrench, out.feedforward, atol=1e-9)
        # and it produces z2_dot = z2d_dot on the model: nu_ddot = d/dt(E^-1) omega + E^-1 omega_dot
        xd = platform_rhs(0.0, x, out.wrench, NOMINAL)
        nu_ddot = (
            world_rates_to_euler_rates_dot(nu, xd[3:6]) @ omega + world_rates_to_euler_rates(nu) @ xd[9:12]
        )
        np.testing.assert_allclose(np.concatenate([xd[6:9], nu_ddot]), a_d, atol=1e-9)


# --- classical SMC ---------------------------------------------------------------------------------
def test_classical_smc_converges_but_chatters_more():
    x0 = start()
    ast = simulate(AdaptiveSuperTwisting(NOMINAL), 1.2, x0)
    cls = simulate(ClassicalSMC(NOMINAL), 1.2, x0)
    late = ast.t >= 0.6
    # both converge (e decays at Lambda = 10 /s once on the surface)
    assert np.abs(cls.sigma[late]).max() < 0.01
    late = ast.t >= 1.0
    assert np.abs(cls.e[late, :3]).max() < 1e-3  # m (measured 2.5e-4: the sign chatter)
    assert np.abs(cls.e[late, 3:]).max() < 1e-4  # rad (measured 8e-6)
    late = ast.t >= 0.6
    # chattering: RMS of the first difference of the wrench after convergence
    rms_ast = np.sqrt(np.mean(np.diff(ast.wrench[late], axis=0) ** 2, axis=0))
    rms_cls = np.sqrt(np.mean(np.diff(cls.wrench[late], axis=0) ** 2, axis=0))
    assert np.all(rms_cls > 50 * rms_ast), (rms_cls, rms_ast)  # measured 503 vs 2.6 N (x)
    # pure sign switches every sample: the wrench jumps by 2 m K
    np.testing.assert_allclose(rms_cls[:3], 2 * 50 * 5.0, rtol=0.05)


def test_boundary_layer_removes_the_chattering():
    r = simulate(ClassicalSMC(NOMINAL, gains=SMCGains(phi=0.05)), 1.2, start())
    assert np.abs(r.e[r.t >= 1.0]).max() < 1e-4
    late = r.t >= 0.6
    assert np.sqrt(np.mean(np.diff(r.wrench[late], axis=0) ** 2)) < 1.0


def simulate_delayed(ctrl, duration, x0, delay):
    """As :func:`simulate` at rest at HOME, with the wrench reaching the platform ``delay``
    cycles late (the feed-forward holds it before the first command arrives); errors (n, 6)."""
    n = int(round(duration / DT))
    x = np.array(x0, dtype=float)
    queue: deque[np.ndarray] = deque()
    errors = np.empty((n, 6))
    for k in range(n):
        out = ctrl.update(x, HOME, np.zeros(6), np.zeros(6), DT)
        queue.append(out.wrench)
        u = queue.popleft() if len(queue) > delay else out.feedforward
        errors[k] = HOME - x[:6]
        t = k * DT
        k1 = _rhs(t, x, u, NOMINAL)
        k2 = _rhs(t, x + 0.5 * DT * k1, u, NOMINAL)
        k3 = _rhs(t, x + 0.5 * DT * k2, u, NOMINAL)
        k4 = _rhs(t, x + DT * k3, u, NOMINAL)
        x = x + DT / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return errors


def test_astsmc_boundary_layer_removes_the_limit_cycle_a_dead_time_sustains():
    """5 ms between command and platform: the super-twisting law keeps a limit cycle (its
    gain grows without bound at sigma = 0); with the band the loop is linear near the
    surface and converges (Boiko & Fridman 2005)."""
    late = {}
    for delta in (0.0, 0.01):
        g = ASTSMCGains(boundary_layer=delta)
        e = simulate_delayed(AdaptiveSuperTwisting(NOMINAL, gains=g), 3.0, start(), delay=5)
        late[delta] = (np.ptp(e[2000:2500], axis=0).max(), np.ptp(e[2500:], axis=0).max())
    first, last = late[0.0]
    assert last > 5e-6 and last > 0.5 * first  # sustained, not decaying
    assert late[0.01][1] < 1e-3 * last


def test_astsmc_boundary_layer_step_by_hand():
    """Inside the band: v = Lambda1 sigma / delta^(1/2) + w and w' = Lambda2 sigma / delta;
    outside it the law is (3.33) unchanged; delta = 0 is the default."""
    np.testing.assert_array_equal(ASTSMCGains().boundary_layer, np.zeros(6))
    x = start(np.array([0.0, 0.0, -0.001, 0.0, 0.0, 0.0]))  # z: sigma = 0.01, the rest 0
    init = np.array([11.0, 11, 11, 5, 5, 5])
    plain = AdaptiveSuperTwisting(NOMINAL, gains=ASTSMCGains(lambda1_init=init))
    ref = plain.update(x, HOME, np.zeros(6), np.zeros(6), DT)
    for delta, inside in ((0.04, True), (0.005, False)):
        ctrl = AdaptiveSuperTwisting(NOMINAL, gains=ASTSMCGains(lambda1_init=init, boundary_layer=delta))
        out = ctrl.update(x, HOME, np.zeros(6), np.zeros(6), DT)
        s = out.sigma[2]
        assert s == pytest.approx(0.01)
        if inside:
            v = init[2] * s / math.sqrt(delta)
            assert ctrl.integral[2] == pytest.approx(DT * out.lambda2[2] * s / delta, rel=1e-12)
            _, e_dot = tracking_errors(x, HOME, np.zeros(6))
            dx_u = platform_rhs(0.0, x, out.wrench, NOMINAL)[6:]
            dx_ff = platform_rhs(0.0, x, out.feedforward, NOMINAL)[6:]
            assert dx_u[2] - dx_ff[2] == pytest.approx(ctrl.gains.lam[2] * e_dot[2] + v, abs=1e-12)
        else:
            np.testing.assert_array_equal(out.wrench, ref.wrench)
            np.testing.assert_array_equal(ctrl.integral, plain.integral)
        np.testing.assert_array_equal(ctrl.lambda1, plain.lambda1)  # the adaptation uses sigma


# --- gains: validation and hand-over ----------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"lam": [10, 10, 10, 10, 10, -1]}, "lam"),
        ({"lam": [10] * 5}, "lam"),
        ({"lambda1_min": np.nan}, "lambda1_min"),
        ({"lambda1_min": 0.0}, "lambda1_min"),
        ({"epsilon": -0.5}, "epsilon"),
        ({"epsilon": float("nan")}, "epsilon"),
        ({"omega": [1.0] * 7}, "omega"),
        ({"eta": [1, 1, 1, 1, 1, float("inf")]}, "eta"),
        ({"sample_time": 0.0}, "sample_time"),
        ({"mu_scale": 0.0}, "mu_scale"),
        ({"mu_scale": float("inf")}, "mu_scale"),
        ({"lambda1_init": [1.0] * 6}, "lambda1_init"),
        ({"lam": "fast"}, "lam"),
        ({"boundary_layer": -0.01}, "boundary_layer"),
        ({"boundary_layer": [0.1] * 5}, "boundary_layer"),
        ({"boundary_layer": np.nan}, "boundary_layer"),
    ],
)
def test_bad_astsmc_gains_name_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ASTSMCGains(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [({"k": [-1.0] * 6}, "k"), ({"phi": -0.1}, "phi"), ({"lam": [1.0, 2.0]}, "lam"), ({"k": np.nan}, "k")],
)
def test_bad_smc_gains_name_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SMCGains(**kwargs)


def test_gain_defaults_and_scalars():
    g = ASTSMCGains()
    np.testing.assert_allclose(g.lambda1_min, [10, 10, 10, 4, 4, 4])
    assert g.epsilon == 0.75 and g.sample_time == 1e-3
    np.testing.assert_allclose(g.omega, 21.213, atol=5e-4)
    np.testing.assert_array_equal(g.lambda1_init, g.lambda1_min)
    np.testing.assert_array_equal(ASTSMCGains(lam=3.0).lam, np.full(6, 3.0))
    with pytest.raises(ValueError):
        g.lam[0] = 1.0  # read-only
    assert ASTSMCGains() == ASTSMCGains() and ASTSMCGains(lam=2.0) != ASTSMCGains()


def test_bad_update_arguments():
    ctrl = AdaptiveSuperTwisting(NOMINAL)
    x = start(np.zeros(6))
    with pytest.raises(ValueError, match="xbar"):
        ctrl.update(x[:6], HOME, np.zeros(6), np.zeros(6), DT)
    with pytest.raises(ValueError, match="z2d_dot"):
        ctrl.update(x, HOME, np.zeros(6), np.full(6, np.nan), DT)
    with pytest.raises(ValueError, match="dt"):
        ctrl.update(x, HOME, np.zeros(6), np.zeros(6), 0.0)
    with pytest.raises(ValueError, match="gains"):
        ctrl.set_gains(SMCGains())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="platform"):
        AdaptiveSuperTwisting(object())  # type: ignore[arg-type]


@pytest.mark.parametrize("cls", [AdaptiveSuperTwisting, ClassicalSMC])
def test_set_gains_takes_effect_at_the_next_update(cls):
    ctrl = cls(NOMINAL)
    old = ctrl.gains
    new = ASTSMCGains(lam=2.0, lambda1_min=20.0) if cls is AdaptiveSuperTwisting else SMCGains(lam=2.0, k=9.0)
    x = start()
    ctrl.update(x, HOME, np.zeros(6), np.zeros(6), DT)
    ctrl.set_gains(new)
    assert ctrl.gains is old  # not yet: the swap happens at the cycle boundary
    e, e_dot = tracking_errors(x, HOME, np.zeros(6))
    out = ctrl.update(x, HOME, np.zeros(6), np.zeros(6), DT)
    assert ctrl.gains is new
    np.testing.assert_allclose(out.sigma, e_dot + 2.0 * e)
    if cls is AdaptiveSuperTwisting:
        np.testing.assert_allclose(out.lambda1, 20.0)  # raised to the new floor
    else:
        np.testing.assert_allclose(out.lambda1, 9.0)


def test_reset_restarts_the_adaptation_and_the_integral():
    ctrl = AdaptiveSuperTwisting(NOMINAL, gains=ASTSMCGains(lambda1_init=[12, 12, 12, 5, 5, 5]))
    x = start()
    for _ in range(50):
        ctrl.update(x, HOME, np.zeros(6), np.zeros(6), DT)
    assert np.abs(ctrl.integral).max() > 0
    assert not np.allclose(ctrl.lambda1, [12, 12, 12, 5, 5, 5])
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.integral, 0.0)
    np.testing.assert_array_equal(ctrl.lambda1, [12, 12, 12, 5, 5, 5])


def test_explicit_discrete_update():
    """One step by hand: w and Lambda1 follow the stated explicit-Euler equations."""
    g = ASTSMCGains(lambda1_init=[11, 11, 11, 5, 5, 5])
    ctrl = AdaptiveSuperTwisting(NOMINAL, gains=g)
    x = start(np.array([0.0, 0.0, -0.001, 0.0, 0.0, 0.0]))  # z: e = +1 mm, sigma = 0.01 < mu
    out0 = ctrl.update(x, HOME, np.zeros(6), np.zeros(6), DT)
    s = out0.sigma
    np.testing.assert_allclose(ctrl.integral, DT * out0.lambda2 * np.sign(s))
    mu = 4 * g.lambda1_start * g.sample_time
    expect = np.maximum(g.lambda1_min, g.lambda1_start + DT * g.omega * np.sign(np.abs(s) - mu))
    np.testing.assert_allclose(ctrl.lambda1, expect)
    assert ctrl.lambda1[2] < 11  # |sigma| < mu: decrease
    v = out0.lambda1 * np.sqrt(np.abs(s)) * np.sign(s)  # w_0 = 0
    _, e_dot = tracking_errors(x, HOME, np.zeros(6))
    corr_acc = g.lam * e_dot + v
    # u - u_FF = h^{-1} corr_acc: on the nominal model it produces exactly that acceleration
    dx_u = platform_rhs(0.0, x, out0.wrench, NOMINAL)[6:]
    dx_ff = platform_rhs(0.0, x, out0.feedforward, NOMINAL)[6:]
    np.testing.assert_allclose(dx_u - dx_ff, corr_acc, atol=1e-12)


def test_mu_scale_widens_the_adaptation_band():
    """``mu = 4 mu_scale Lambda1 T_e``; the default 1 is (3.34) and changes nothing."""
    assert ASTSMCGains().mu_scale == 1.0 and ASTSMCGains(mu_scale=1.0) == ASTSMCGains()
    assert ASTSMCGains(mu_scale=2.0) != ASTSMCGains()
    x = start(np.array([0.0, 0.0, -0.001, 0.0, 0.0, 0.0]))  # z: sigma = 0.01
    init = np.array([11.0, 11, 11, 5, 5, 5])
    outs = {}
    for scale in (1.0, 0.1):  # band on z: 0.044 and 0.0044
        ctrl = AdaptiveSuperTwisting(NOMINAL, gains=ASTSMCGains(lambda1_init=init, mu_scale=scale))
        outs[scale] = (ctrl.update(x, HOME, np.zeros(6), np.zeros(6), DT), ctrl.lambda1)
    for scale, (out, _) in outs.items():
        np.testing.assert_allclose(out.mu, 4 * scale * init * 1e-3)
    assert outs[1.0][1][2] < 11  # |sigma| = 0.01 inside the band 0.044: Lambda1 falls
    assert outs[0.1][1][2] > 11  # outside the band 0.0044: it grows
    reference = AdaptiveSuperTwisting(NOMINAL, gains=ASTSMCGains(lambda1_init=init))
    ref = reference.update(x, HOME, np.zeros(6), np.zeros(6), DT)
    np.testing.assert_array_equal(ref.wrench, outs[1.0][0].wrench)  # default-preserving


def test_from_robot_uses_the_nominal_platform_and_sample_time():
    mic = load_robot("micarosi")
    ctrl = AdaptiveSuperTwisting.from_robot(mic)
    assert ctrl.params.platform is mic.controller_platform
    assert ctrl.params.g == mic.gravity
    assert ctrl.gains.sample_time == mic.sample_times.control
    x = np.zeros(12)
    x[:3] = [0.0, 0.0, 0.85]
    out = ctrl.update(x, x[:6], np.zeros(6), np.zeros(6), DT)
    assert out.wrench[2] == pytest.approx(mic.controller_platform.mass * mic.gravity)
    assert ClassicalSMC.from_robot(mic).params.platform is mic.controller_platform
