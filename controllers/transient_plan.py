"""A torque transient for a declared wrench step, planned on the robot linearised where it is.

When :class:`controllers.wrench_kalman.WrenchStepDetector` declares a force step ``f``
``L`` samples after its onset, the stack is told it and answers it statically (its
feed-forward subtracts the wrench before the tension distribution); what the stack's
feedback cannot do is cancel the first tens of milliseconds, in which the step moves
the platform through the drums and the elastic cables (the ~60 Hz drum-on-cable mode)
before the changed tensions arrive.  :class:`StepTransientPlanner` plans, for one
declared step, the motor torques to add to the stack's over the next ``horizon``
periods, and predicts what the whole answer does to the robot (the figures measured for
1.--3. were taken with the plant's earlier handling of drum reversals,
:func:`cdpr.plant._reversed_speed`, except those of the fade; those of 4.--6. with the
present one):

1. **The model where the robot is.**  The observer's model (a :class:`cdpr.plant.Plant`
   of the controller's robot file, :class:`~controllers.wrench_kalman.ModelWrenchObserver`)
   at the declaring sample -- moving along the trajectory, under its torques, the step
   taken in -- is linearised over one period (:func:`cdpr.linearisation.linearise_period`) and
   augmented with the drives' torque path (:func:`~controllers.wrench_kalman.torque_path`).
   The filters' models, designed at rest at poses 0.06 m apart, are not accurate enough
   for this: with the one 26 mm from the robot, the robot turned by 0.034 deg of yaw
   10 ms after the onset of the -100 N push and its static answer, where that model
   predicted 0.019 deg; a model at the robot's own pose predicted 0.0247 against
   0.0253 deg (measured, torques otherwise held).
2. **The answer.**  With ``X_q`` the augmented state after period ``q`` (period 0 the
   first with the step), the step acts from ``q = 0``, the stack's static answer
   ``rho S f`` (``S`` the tension distribution's sensitivity to a told wrench at the
   pose, N per N) from ``q = L``, and the planned torques ``u_0 .. u_{H-1}`` from
   ``q = L``.  ``u`` minimises, over ``K = L + H + tail`` periods (the thesis's
   orientation criterion is what the weights stress)::

       sum_q |W_r rot_q|^2 + |W_p pos_q|^2 + |W_f (f_q - S f)|^2  +  |W_u u|^2

   subject to every predicted cable tension inside ``[f_min + margin, f_max - margin]`` and
   ``|u| <= max_torque``: a convex quadratic programme, dense, solved exactly by DAQP's
   dual active-set method (Arnstroem, Bemporad & Axehill, IEEE TAC 67 (2022)).  Without the tension bound
   the least-squares optimum slackens cables (it planned -15 N on the MiCaRoSi's -100 N
   push, and the real loop lost a cable for 6 ms and turned by 0.08 deg; measured): the
   drums can only pull.  Only the tensions the planned torques reach are bounded (in the
   first periods, before they arrive through the torque path, the step does what it
   does); if no plan keeps the margin, the limits themselves are tried, and if none keeps
   those, the plan adds nothing (``status`` says why) and only the static answer is
   predicted.  The model is linearised with its viscous friction only
   (:meth:`cdpr.plant.Plant.drop_dry_friction`): a sliding drum's Coulomb torque has no
   derivative, and a drum at rest under it would not answer a small torque change at all
   (at the circle's start that linearisation planned nothing).
3. **The stack does not fight it.**  Added to the stack's torques, the transient moves
   the drums, and the stack's feedback reads that as an error and undoes it (added
   alone, two transients left the push's peak where telling alone did: 0.092 and 0.096
   against 0.0955 deg; measured).  So for the ``K``
   periods of the plan the stack is handed the measurement *minus what the plan
   predicts* (internal model control: the stack's feedback acts on what the model did
   not foresee): the encoder lengths plus ``rho`` times the predicted motor angles
   (lengths pay out as the angles fall), the speeds likewise, and less the stretch
   ``l c dT`` its stretch compensation adds for the told step's tensions ``dT = S df``
   (``c`` the cable compliance, 1/N), which the true cables reach only through the
   transient.  Without that last term the stack read a pose error of the stretch's
   size and turned the platform by 0.086 deg (a prototype of this module; measured).
   The correction fades out over the plan's last ``fade`` periods (a raised cosine).  At
   the plan's end the stack meets what the model left, the torque-driven robot's slow
   drift with the torques held: cut off at once, it turned the platform by 0.032 deg
   100 ms after the -100 N push at 2 s on the circle against 0.009 within the plan (the
   true step told 3 ms after the onset; measured), faded over 40 periods 0.017 deg, and
   with 40 periods of planned torque instead of 20 (which hold the model still through
   the tail) 0.0096 deg, the peak then the push's first.
4. **The drums' Coulomb friction.**  The transient swings the motor speeds by up to
   10 rad/s about nominal speeds of 1--3 rad/s, so drums reverse, and each reversal turns
   their sliding friction round: a torque of ``2 tau_c`` (the model's Coulomb level,
   :attr:`cdpr.plant.Plant.coulomb_level`) that the smooth model lacks.  Open loop, the
   robot left that model's prediction by 0.016 deg within 25 ms (measured).  Before the
   plan's first torque arrives (period ``L + dead``) the step and the static answer alone
   decide which drums reverse, and their friction (:func:`coulomb_deviation`: the share of
   each period a drum spends reversed) enters the programme as a known torque on the
   drums.  From then on the plan cancels the friction its own prediction implies, with
   commands ``dead`` periods ahead and the lag inverted, so that the robot moves as the
   smooth model predicts: within 0.0022 deg over 25 ms (measured,
   ``tests/controllers/test_transient_plan.py``).  ``torques`` therefore runs to the end of
   the prediction.  Putting every reversal into the programme instead, by solving it
   again with the friction of the last solution, did not converge: the reversals moved
   between passes and the predicted peak with them (0.025--0.035 deg over six passes on
   the -100 N push; measured).
5. **Re-plans.**  A step declared 3 samples after its onset is estimated from 3 samples;
   one sample later :class:`~controllers.wrench_kalman.WrenchStepDetector` (``refine``)
   fits it again on 4, and :meth:`StepTransientPlanner.plan` with ``previous`` plans anew
   on that estimate: the torques already sent stay, the stack was told the first estimate
   until then, and the linearisation is the first plan's.  On the MiCaRoSi's six edges the
   estimates' errors fell from 1.7--10.3 N to 2.4--3.3 N (measured).

6. **The torque weight.**  ``W_u`` keeps the plan small where the cost is flat; it also
   bounds how hard the plan answers.  For the 50 N payload at 2 s on the circle, told 3 ms
   after its onset, the plan predicted a peak of 0.016 deg with ``W_u`` = 20 per N m,
   0.011 with 5 and 0.0088 with 1 (there at the 3 N m limit; measured): the bound the
   earlier note gave for a step known 3 ms late (0.015 deg) was this weight's, not the
   robot's.  In the loop 1 per N m held the payload better and the pushes worse (10 s
   excerpts at 6.3 and 8.9 s: payload 0.0095 / 0.013 deg, pushes 0.019 / 0.014) and 5
   did best on the pushes (0.009 / 0.013) with the payload at 0.012 / 0.014 deg (20:
   0.017 / 0.015 and 0.013 / 0.014), so the default is 5.

On the -100 N push at 2 s on the circle, the true force told 2 ms late, the stack alone
turns the platform by 0.083 deg and with the plan by 0.0039 deg
(``tests/controllers/test_transient_plan.py``); in ``micarosi_disturbance_observed``'s
loop with the detector's estimates (``micarosi_disturbance_planned``, steps declared 3
samples after their onset and, as designed until then, re-planned a sample later) the
peak falls from 0.140 to a median 0.019 deg, 0.012--0.029 deg over eight runs of the same
robot (platform masses within 4e-5 of each other), two to four of the six edges over 0.01
deg; re-planned at each of the four samples after, on refits that replay the observer's
model (``scenarios.micarosi_disturbance.PLANNED_REPLAY``), a median 0.0125 deg over
sixteen such runs, 0.0103--0.0185 deg, and with ``W_u`` = 2 no lower (median 0.0127
deg over eight of them against 0.0117, though two of the eight within 0.01 deg; single
runs of the earlier design whose ``W_u`` differed by 1 % or whose arithmetic differed by
rounding: 0.0152--0.0220 deg; with ``W_u`` = 20: 0.0176--0.0227 deg over three runs;
all measured).  At this scale the loop
answers sub-percent changes of the torques, or rounding, by as much as the criterion
(the estimates' quantisation errors are drawn anew), so variants are judged over
several runs.

What is left is the estimate's error.  With each declared step's force replaced by the
true step at the same sample (``micarosi_disturbance_planned_true``) the peak is 0.0104
deg, every edge's 6--7 ms after it, where the plans predict theirs (the payload's
predicted 0.0102 deg), and with ``W_u`` = 2 or 1 per N m 0.0093 and 0.0085 deg: the
whole run within the criterion (measured).  With the detector's estimates the peaks that
pass 0.01 deg come 25--83 ms after the edge instead: the stack's answer to the
estimate's error, a step it was not told, which the thesis's stack lets through at about
0.007 deg per N if it scales as the untold 50 N payload's 0.34 deg does (the payload's
estimate was 2.3 N off after its refit, its peak 0.0153 deg at 32 ms, in a run before
the last reordering of the arithmetic).  Refits at more samples did not help in single
runs (at each of the first two samples after the declaration: 0.0126, 0.0171 and 0.0167
deg over three whole runs, ``W_u`` 5, 4.95 and 5.05; three samples: 0.0158 deg;
:class:`~controllers.wrench_kalman.WrenchStepDetector`), but over sixteen runs of the
same robot refits at each of the first four lowered the mean peak from 0.0197 to 0.0152
deg (``scenarios.micarosi_disturbance.PLANNED_REFINE``).  Fitting on the signature of
this module's linearisation, which differs from the observer filter's by 0.4--2 % over 4
samples, did not help either; what the linear signature misses is the drums' Coulomb
friction where the step reverses them, which replaying the observer's model takes in
(``scenarios.micarosi_disturbance.PLANNED_REPLAY``), and the rest is the encoders'
quantisation and the stiction the model lacks
(:class:`~controllers.wrench_kalman.WrenchStepDetector`; measured).  Open loop (the stack's
commands of a run without the step replayed, plus the static answer and the plan), at
8.9 s on the circle under the -100 N push, the robot stays within 0.0016 deg of the
prediction after 24 ms and 0.0018 deg after 48 ms, with the replayed static answer
following the pose along the circle as the stack's does (held at the declaring pose's
``S f`` instead, it yawed away by 0.013 deg after 48 ms, linear in the step: the
constant answer's error along the circle).  The estimate's error counts most where it is
largest: declared 2 samples after the onset the -100 N push read 17 N along y, and the
plan that followed it turned the platform by 0.17 deg (measured with the plant's earlier
handling of drum reversals, :func:`cdpr.plant._reversed_speed`).

A plan takes 0.033 s here, median (p99 0.065 s; ``benchmarks/transient_plan.py``), and
a re-plan 3.3 ms (p99 5.3 ms).  Of a plan, the linearisation (84 periods of the model)
takes 7 ms, the programme's matrices 10 ms and DAQP 13--16 ms, nearly all of it the
setup that factors the programme (the active-set iterations, 18--20, take about 1 ms).
The matrices and DAQP's workspace depend on the linearisation alone, in periods counted
from the plan's first torque, so a re-plan keeps both and only updates the linear term
and the bounds, the last active set its warm start
(``test_a_re_plan_on_the_kept_workspace_finds_the_fresh_optimum``).  Before, a plan took
0.074 s and a re-plan 0.032 s: the plant's copies copied its frozen description and
scipy took the orientation difference from rotation matrices (the linearisation 78 ms;
:meth:`cdpr.plant.Plant.probe_copy`; measured), and each plan set DAQP up anew.  Solving
on a growing set of the violated tension rows instead (3 passes, 23 rows) reached the
same optimum in the same 13 ms as the whole programme (measured).  OSQP, which planned
before, took 0.6 s on the same programme, 925 iterations to its 1e-4 tolerances, and
stopped at a cost 0.008 % above DAQP's optimum with bounds violated by 4e-4 (DAQP:
5e-14; measured): an operator-splitting method factors this dense problem as a sparse
one, and its cost is flat along some torque directions.

It is not yet a real-time computation: in simulation the loop waits for it.  Nor can
the linearisation simply be made ahead, in the background along the trajectory: the
observer's model linearised 5 periods before the declaration (before the onset, without
the step) gave the same run (0.0152 against 0.0153 deg, before the last reordering of
the arithmetic), but 20 periods before 0.026 and 100 periods before 0.035 deg, the peaks
then 70--100 ms after the edges (whole runs of ``micarosi_disturbance_planned``, the
tensions and speeds at the onset taken from the model at the declaration as here; one
run each, so within the spread of a few thousandths of a degree that sub-percent changes
already give, but the late peaks are the old model's).  A real-time first plan therefore
needs the linearisation, the matrices and DAQP's setup within about 5 ms of the step,
some six times faster than now.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, replace

import daqp
import numpy as np
import numpy.typing as npt

from cdpr.linearisation import linearise_period
from cdpr.plant import Plant
from cdpr.signals import Measurement
from cdpr.types import FloatArray
from controllers.stack import Stack
from controllers.wrench_kalman import dead_periods, torque_path

#: DAQP's exit flags (Arnstroem, Bemporad & Axehill 2022) as a plan's ``status``
_DAQP_EXIT = {
    1: "solved",
    2: "solved with soft constraints relaxed",
    -1: "primal infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "nonconvex",
    -6: "initial active set overdetermined",
}


@dataclass(frozen=True)
class TransientWeights:
    """Weights and limits of :class:`StepTransientPlanner`'s programme.

    Attributes
    ----------
    rotation : per rad of platform rotation (world rotation vector); 1 / (0.001 deg)
    position : per m of platform position error; 1 / (0.1 mm)
    tension : per N of tension away from the static answer's
    torque : per N m of planned torque (keeps the plan small where the rest is flat; module
        docstring, 6.)
    horizon : periods of planned torque, ``H``
    tail : periods after the planned torques that the cost still counts
    tension_margin : N inside the robot file's tension limits the plan keeps every cable
    max_torque : N m, the largest planned torque on a motor
    fade : the last periods of the plan over which the correction handed to the stack
        fades out (a raised cosine; module docstring, 3.)
    """

    rotation: float = 1.0 / math.radians(0.001)
    position: float = 1e4
    tension: float = 0.05
    torque: float = 5.0
    horizon: int = 40
    tail: int = 60
    tension_margin: float = 5.0
    max_torque: float = 3.0
    fade: int = 40

    def __post_init__(self) -> None:
        for name in ("rotation", "position", "tension", "torque", "tension_margin", "max_torque"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"TransientWeights.{name} must be finite and >= 0, got {v}")
        if self.torque <= 0 or self.max_torque <= 0:
            raise ValueError("TransientWeights.torque and max_torque must be > 0 (strict convexity)")
        if not 0 <= self.fade <= self.horizon + self.tail:
            raise ValueError(f"fade must be within 0 and horizon + tail periods, got {self.fade}")
        if self.horizon < 1 or self.tail < 0:
            raise ValueError(f"horizon must be >= 1 and tail >= 0 periods, got {self.horizon}, {self.tail}")


@dataclass(frozen=True)
class TransientPlan:
    """One planned answer to a declared step; see the module docstring.

    Attributes
    ----------
    onset : the cycle whose sample was the last before the step
    samples : ``L``, the samples after the onset at which the step was declared (the plan's
        torques start at cycle ``onset + L``)
    force : (3,) N, the declared step
    torques : (K - L, m) N m, added to the stack's motor torques at cycles ``onset + L + i``:
        the planned torques (the first ``H``) plus the friction cancellation
    sent : (L, m) N m, what the earlier plans of the same step (a re-plan's ``previous`` and
        theirs) sent at cycles ``onset .. onset + L - 1``; zero for a first plan
    motion : (K, 2m) predicted deviation of the motor angles (rad) and speeds (rad/s) at the
        samples ``onset + 1 + q``, of the step, the stack's static answer and the torques
    rotation : (K, 3) rad, the predicted platform rotation (world rotation vector)
    tensions : (K, m) N, the predicted cable tensions
    told : (K, 3) N, the force the stack is told in each period as the plan assumes (0 before
        the first declaration, then each declared or refined estimate from its sample on)
    sensitivity : (m, 3) N/N, the stack's static tensions per N of told force, ``S``
    rho : (m,) m, the stack's drum radii (length per motor angle)
    compliance : 1/N, the cable compliance ``1 / (E A)`` the stack's stretch compensation uses
    friction : (K, m) N m, the predicted Coulomb friction torque on the motors less the one at
        the nominal speeds, in each period (nonzero where the transient reverses a drum)
    fade : the last periods of the prediction over which :meth:`measurement`'s correction fades
    status : the QP solver's status: ``"solved"``, ``"solved without the margin"`` (only the
        robot file's limits could be kept) or what the solver reports (no transient then)
    plan_s : wall time of the planning, s
    """

    onset: int
    samples: int
    force: FloatArray
    torques: FloatArray
    sent: FloatArray
    motion: FloatArray
    rotation: FloatArray
    tensions: FloatArray
    told: FloatArray
    sensitivity: FloatArray
    rho: FloatArray
    compliance: float
    friction: FloatArray
    fade: int
    status: str
    plan_s: float

    def torque(self, cycle: int) -> FloatArray:
        """Torques (m,) N m to add at ``cycle`` (zero outside the plan)."""
        i = cycle - self.onset - self.samples
        if 0 <= i < self.torques.shape[0]:
            return self.torques[i].copy()
        return np.zeros(self.torques.shape[1])

    def active(self, cycle: int) -> bool:
        """Whether ``cycle``'s sample is inside the plan's prediction."""
        return 0 <= cycle - self.onset - 1 < self.motion.shape[0]

    def measurement(self, meas: Measurement, cycle: int, told_change: FloatArray) -> Measurement:
        """``meas`` (the sample of ``cycle``) less what the plan predicts for it, for the
        stack: lengths ``+ rho theta_pred - l c S df`` (m), speeds ``+ rho omega_pred``
        (m/s), motor angles ``- theta_pred`` (rad), with ``told_change`` (3,) N the force
        told to the stack *up to the previous cycle* less what it was told before the onset:
        :meth:`Stack.update` corrects the encoder lengths with the previous cycle's tensions,
        so a force told now reaches its stretch compensation a cycle later.  (Handed the
        force told now, the stack's pose jumped by the stretch of the whole step for the
        declaring sample: 0.04 deg of yaw in the forward kinematics on the -100 N push, which
        the differentiator took in; measured.)  ``meas`` itself outside the plan."""
        q = cycle - self.onset - 1
        P = self.motion.shape[0]
        if not 0 <= q < P:
            return meas
        into = q - (P - self.fade)  # periods into the fade
        weight = 1.0 if into < 0 else 0.5 * (1.0 + math.cos(math.pi * (into + 1) / (self.fade + 1)))
        m = self.torques.shape[1]
        theta, omega = weight * self.motion[q, :m], weight * self.motion[q, m:]
        lengths = meas.lengths + self.rho * theta
        lengths = lengths - weight * lengths * self.compliance * (self.sensitivity @ told_change)
        return replace(
            meas,
            lengths=lengths,
            velocities=meas.velocities + self.rho * omega,
            motor_angles=meas.motor_angles - theta,
        )


def coulomb_deviation(omega_nom: FloatArray, deviation: FloatArray, tau_c: float) -> FloatArray:
    """The Coulomb friction torque on the motors (N m, the sign of a motor torque) less the one
    at the nominal speeds, per period: ``-tau_c (s_q - sign(omega_nom))`` with ``s_q`` the mean
    of ``sign(omega)`` over period ``q``, the speed ``omega_nom + deviation`` taken linear
    between the samples (the onset's deviation is 0).  ``omega_nom`` (m,) rad/s, ``deviation``
    (K, m) rad/s the predicted speed deviation after each period."""
    b = omega_nom + deviation
    a = np.vstack([omega_nom[None], b[:-1]])
    cross = a * b < 0  # the speed changes sign inside the period: the time share of each
    mean = np.where(cross, np.sign(b) * (np.abs(b) - np.abs(a)) / np.where(cross, np.abs(a) + np.abs(b), 1.0),
                    np.sign(a + b))  # fmt: skip
    return -tau_c * (mean - np.sign(omega_nom))


@dataclass
class _Programme:
    """What of a step's programme depends on the linearisation alone, in periods counted
    from the plan's first torque (period ``L``): the states (H + tail, N, nv) and tensions
    per planned torque, the cost rows ``Psi``, the Hessian, the tension rows the torques
    reach and DAQP's workspace, set up on them once (its setup, factoring the programme,
    was most of a plan's QP time: 13--25 ms against 1 ms for the iterations)."""

    cols: FloatArray
    Psi: FloatArray
    Hq: FloatArray
    reach: npt.NDArray[np.bool_]
    Cr: FloatArray
    solver: daqp.Model | None = None


@dataclass
class _Linear:
    """The robot linearised for one step's plans (:meth:`StepTransientPlanner._linearise`):
    the one-period map with the torque path ``F, G`` and the step's ``Ea`` (N, 3), the drums'
    own torque input ``Bd`` (N, m), the tensions ``Cf`` (m, N), the motor angles' first row,
    the period (s), the stack's sensitivity ``S`` (m, 3), the Coulomb level (N m) and the
    tensions (N) and motor speeds (rad/s) at the onset (the first plan sets the last two);
    ``programme`` the first plan's, which its re-plans reuse."""

    F: FloatArray
    G: FloatArray
    Ea: FloatArray
    Bd: FloatArray
    Cf: FloatArray
    angles: int
    period: float
    S: FloatArray
    tau_c: float
    tension: FloatArray
    speed: FloatArray
    programme: _Programme | None = None


class StepTransientPlanner:
    """Plans :class:`TransientPlan` s for ``stack`` (whose ``td``, ``kin`` and ``rho`` give
    the static answer) on the drives' torque path ``dead_time`` / ``lag`` (s); see the module
    docstring."""

    def __init__(
        self, stack: Stack, dead_time: float, lag: float, weights: TransientWeights | None = None
    ) -> None:
        self.stack = stack
        self.weights = TransientWeights() if weights is None else weights
        self.dead = dead_periods(dead_time, stack.dt)
        self.lag = float(lag)
        robot = stack.robot
        self.f_min = float(robot.tension.min) + self.weights.tension_margin
        self.f_max = float(robot.tension.max) - self.weights.tension_margin
        #: cable compliance 1 / (E A), 1/N: what the stack's stretch compensation uses
        self.compliance = 1.0 / float(robot.cable.axial_stiffness)
        self._last: tuple[int, _Linear] | None = None  # the last first plan's onset and model

    @staticmethod
    def _respond(F: FloatArray, B: FloatArray, inputs: FloatArray) -> FloatArray:
        """The states (K, N) after each period of ``X_{q+1} = F X_q + B inputs_q`` from 0."""
        out = np.empty((inputs.shape[0], F.shape[0]))
        X = np.zeros(F.shape[0])
        for q in range(inputs.shape[0]):
            X = F @ X + B @ inputs[q]
            out[q] = X
        return out

    def sensitivity(self, pose: npt.ArrayLike) -> FloatArray:
        """The stack's static tensions per N of told force at ``pose`` (m, 3): the tension
        distribution's answer to the holding wrench less a unit told force along each axis
        (a difference of 1 N; the closed form is affine where no bound is active)."""
        st = self.stack
        P = np.asarray(pose, dtype=float)
        _, J = st.kin.lengths_jacobian(P)
        A = -J.T
        w0 = A @ st.hold_tensions(P)
        base, ok = st.td(A, w0)
        if not ok:
            raise ValueError(f"the tension distribution finds no holding tensions at pose {P}")
        S = np.empty((st.robot.m, 3))
        for i in range(3):
            e = np.zeros(6)
            e[i] = 1.0
            S[:, i] = st.td(A, w0 - e)[0] - base  # told +e: the cables are asked for -e
        return S

    def _linearise(self, model: Plant, torque: npt.ArrayLike, pose: npt.ArrayLike) -> _Linear:
        """The robot linearised at the declaring sample, with the torque path (module docstring, 1.)."""
        m = model.params.m
        tau_c = model.coulomb_level
        smooth = copy.deepcopy(model)
        smooth.drop_dry_friction()  # drums at rest would not answer (B = 0); sliding, it is constant
        lin = linearise_period(smooth, torque)
        F, G, Ea = torque_path(lin, self.dead, self.lag)
        N, n = F.shape[0], lin.n
        Cf = np.zeros((m, N))
        Cf[:, :n] = lin.C_tension
        Bd = np.zeros((N, m))
        Bd[:n] = lin.B  # a torque on the drums themselves, not through the drives' path
        return _Linear(
            F=F, G=G, Ea=Ea[:, :3], Bd=Bd, Cf=Cf, angles=lin.angle_rows.start, period=lin.period,
            S=self.sensitivity(pose), tau_c=tau_c, tension=np.asarray(model.state.tension, dtype=float),
            speed=np.asarray(model.state.motor_velocity, dtype=float),
        )  # fmt: skip

    def _rows(self, Z: FloatArray, T: FloatArray) -> FloatArray:
        """The cost's residual rows (rotation, position, tension) of state responses Z
        (periods, N, c) whose tensions are T (periods, m, c)."""
        w, c = self.weights, Z.shape[2]
        rot, pos = (w.rotation * Z[:, 3:6]).reshape(-1, c), (w.position * Z[:, 0:3]).reshape(-1, c)
        return np.concatenate([rot, pos, (w.tension * T).reshape(-1, c)])

    def _programme(self, lm: _Linear) -> _Programme:
        """The parts of the programme that depend on the linearisation ``lm`` alone
        (:class:`_Programme`), in periods counted from the plan's first torque."""
        w = self.weights
        F, G, Cf = lm.F, lm.G, lm.Cf
        m, H = Cf.shape[0], w.horizon
        P, N, nv = H + w.tail, F.shape[0], H * m
        # impulse responses F^j G (P, N, m): the state after period r of a command at period i
        # is Phi[r - i]
        Phi = np.empty((P, N, m))
        Phi[0] = G
        for j in range(1, P):
            Phi[j] = F @ Phi[j - 1]
        cols = np.zeros((P, N, nv))  # the state after each period per planned torque
        for i in range(H):
            cols[i:, :, i * m : (i + 1) * m] = Phi[: P - i]
        Ct3 = np.einsum("ij,kjc->kic", Cf, cols)  # (P, m, nv) the tensions per planned torque
        Psi = self._rows(cols, Ct3)
        Ct = Ct3.reshape(P * m, nv)
        reach = np.abs(Ct).max(axis=1) > 1e-9
        Hq = np.ascontiguousarray(Psi.T @ Psi + w.torque**2 * np.eye(nv))
        return _Programme(cols=cols, Psi=Psi, Hq=Hq, reach=reach, Cr=np.ascontiguousarray(Ct[reach]))

    @staticmethod
    def _solve(prog: _Programme, q_lin: FloatArray, hi: FloatArray, lo: FloatArray) -> tuple[FloatArray, int]:
        """Solve the programme with the linear term ``q_lin`` and the bounds ``lo`` .. ``hi``
        (the torques' own, then the rows of ``Cr``): on DAQP's workspace of ``prog``, set up
        at the first call and updated after (its active set carried over as a warm start)."""
        solver = prog.solver
        if solver is None:
            solver = daqp.Model()
            sense = np.zeros(hi.shape[0], dtype=np.int32)  # inequalities, none active at the start
            flag = solver.setup(prog.Hq, q_lin, prog.Cr, hi, lo, sense)[0]
            if flag >= 0:  # a workspace whose setup failed cannot be updated: the next call sets up again
                prog.solver = solver
        else:
            flag = solver.update(f=q_lin, bupper=hi, blower=lo)
        if flag < 0:
            return np.full(prog.Hq.shape[0], math.nan), int(flag)
        x, _, exitflag, _ = solver.solve()
        return np.asarray(x, dtype=float), int(exitflag)

    def plan(
        self,
        model: Plant,
        torque: npt.ArrayLike,
        pose: npt.ArrayLike,
        force: npt.ArrayLike,
        samples: int,
        onset: int,
        previous: TransientPlan | None = None,
    ) -> TransientPlan:
        """Plan the answer to the force step ``force`` (3,) N declared ``samples`` (>= 1)
        samples after the onset cycle ``onset``: ``model`` is the observer's model at the
        declaring sample, the step taken in (:meth:`ModelWrenchObserver.jump`; copied, not
        changed), ``torque`` (m,) N m the motor torques it is under, ``pose`` (6,) the pose
        the stack holds there (for ``S``).  The robot is linearised there, ``samples``
        periods after the onset (the map changes little in 2--4 ms), and the tensions at
        the onset are the model's less the step's predicted effect since.

        ``previous``, this planner's last plan of the same step (same ``onset``, fewer
        ``samples``), makes this a re-plan on a refined estimate (module docstring, 5.): its
        torques up to now are sent and stay, the stack was told its force from its samples
        on and is told ``force`` from now, and its linearisation is reused (``model``,
        ``torque`` and ``pose`` are not read)."""
        t0 = time.perf_counter()
        f = np.asarray(force, dtype=float)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise ValueError(f"force must be a finite (3,) force (N), got {force!r}")
        if samples < 1:
            raise ValueError(f"samples must be >= 1 (the step is seen after its onset), got {samples}")
        w = self.weights
        L = int(samples)
        if previous is None:
            lm = self._linearise(model, torque, pose)
            self._last = (int(onset), lm)
        else:
            if previous.onset != onset or not previous.samples < L:
                raise ValueError(
                    f"a re-plan needs the previous plan of the same onset ({previous.onset}) at fewer"
                    f" samples ({previous.samples}), got onset {onset} and {L} samples"
                )
            if self._last is None or self._last[0] != onset:
                raise ValueError(f"the plan of onset {onset} was not this planner's last")
            lm = self._last[1]
        F, G, Cf, S = lm.F, lm.G, lm.Cf, lm.S
        m, H = Cf.shape[0], w.horizon
        K = L + H + w.tail
        N = F.shape[0]
        # what the stack is told per period and what the drives were already sent
        told = np.zeros((K, 3))
        commands = np.zeros((K, m))
        if previous is not None:  # a chain of re-plans: all the earlier ones sent stays
            told[:L] = previous.told[:L]
            commands[: previous.samples] = previous.sent
            commands[previous.samples : L] = previous.torques[: L - previous.samples]
        told[L:] = f
        comp = self.stack.rho[:, None] * S  # (m, 3) N m per N: the stack's static answer
        steps = np.broadcast_to(f, (K, 3))
        # the step from period 0, the stack's static answer and the commands sent
        free = self._respond(F, lm.Ea, steps) + self._respond(F, G, told @ comp.T + commands)
        if previous is None:
            # the tensions and motor speeds at the onset: the model's now less what the step
            # has done since
            lm.tension = lm.tension - Cf @ free[L - 1]
            lm.speed = lm.speed - free[L - 1, lm.angles + m : lm.angles + 2 * m]
        if lm.programme is None:
            lm.programme = self._programme(lm)
        prog = lm.programme
        before = np.broadcast_to(lm.tension, (K, m))
        # the drums' Coulomb friction (module docstring, 4.): before the plan's first torque
        # arrives (period L + dead), the step, the static answer and what was sent decide which
        # drums reverse, and that friction is a known torque on the drums the programme includes
        speed = slice(lm.angles + m, lm.angles + 2 * m)
        first = min(L + self.dead, K)  # the first period a command of the plan acts in
        d = np.zeros((K, m))
        d[:first] = coulomb_deviation(lm.speed, free[:first, speed], lm.tau_c)
        known = free + self._respond(F, lm.Bd, d)  # (K, N) all but the planned torques
        nv = H * m
        # the cost's linear term: only the periods from L on depend on the planned torques
        ahead = known[L:]
        r0 = self._rows(ahead[:, :, None], (ahead @ Cf.T)[:, :, None])[:, 0]
        r0[-(K - L) * m :] -= w.tension * np.tile(S @ f, K - L)  # tensions count from the static answer S f
        q_lin = prog.Psi.T @ r0
        # bound only the tensions the planned torques reach (before they arrive, through the
        # torque path, the step's first periods are what they are)
        free_t = (before[L:] + ahead @ Cf.T).ravel()[prog.reach]
        u, status = np.zeros(nv), "not run"  # no feasible plan: the static answer alone
        limits = self.stack.robot.tension
        bounds = ((self.f_min, self.f_max, ""), (limits.min, limits.max, " without the margin"))
        for t_lo, t_hi, note in bounds:  # the margin first
            # DAQP: the first nv bounds are the torques' own, the rest the rows of Cr
            lo = np.concatenate([np.full(nv, -w.max_torque), t_lo - free_t])
            hi = np.concatenate([np.full(nv, w.max_torque), t_hi - free_t])
            x, flag = self._solve(prog, q_lin, hi, lo)
            status = _DAQP_EXIT.get(int(flag), f"DAQP exit flag {flag}")
            if flag == 1 and np.all(np.isfinite(x)):
                u = np.asarray(x, dtype=float)
                status += note
                break
        commands[L : L + H] += u.reshape(H, m)
        Xs = known.copy()
        Xs[L:] += (prog.cols.reshape((K - L) * N, nv) @ u).reshape(K - L, N)
        # from period ``first`` on, the Coulomb torque the predicted speeds imply is cancelled
        # by commands ``dead`` periods ahead, the lag inverted: the robot then moves as the
        # smooth model predicts; the prediction keeps the cancellation's own (model) effect
        late = np.zeros((K, m))
        late[first:] = coulomb_deviation(lm.speed, Xs[:, speed], lm.tau_c)[first:]
        wanted = np.zeros((K + 1, m))  # the delivered torque deviation, from period first - 1
        wanted[first:K] = -late[first:]
        a = math.exp(-lm.period / self.lag) if self.lag > 0 else 0.0
        cancel = np.zeros((K, m))
        for q in range(first, K):  # commands at the cycles onset + q - dead
            cancel[q - self.dead] = (wanted[q] - a * wanted[q - 1]) / (1.0 - a)
        commands += cancel
        d += late
        Xs = Xs + self._respond(F, G, cancel) + self._respond(F, lm.Bd, late)
        return TransientPlan(
            onset=int(onset),
            samples=L,
            force=f.copy(),
            torques=commands[L:],
            sent=commands[:L].copy(),
            motion=Xs[:, lm.angles : lm.angles + 2 * m].copy(),  # angles, speeds
            rotation=Xs[:, 3:6].copy(),
            tensions=before + Xs @ Cf.T,
            told=told,
            sensitivity=S,
            rho=self.stack.rho.copy(),
            compliance=self.compliance,
            friction=d,
            fade=w.fade,
            status=status,
            plan_s=time.perf_counter() - t0,
        )
