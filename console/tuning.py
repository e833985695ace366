"""Live tuning: the console's gain sliders and how they map onto ``PUT /gains``.

The service's :class:`server.api.GainsModel` (read with ``GET /gains``) holds the
ASTSMC gains of thesis (3.30)--(3.35) as 6-vectors, one value per pose coordinate
``[x, y, z, roll, pitch, yaw]``, plus scalars.  The console tunes the vectors as two
sliders each, *translation* (axes 0-2) and *rotation* (axes 3-5) -- the grouping the
thesis uses (Table 3.3) -- and the scalars as one slider each:

===================  ===================  ===============================================
slider               GainsModel field     meaning (units)
===================  ===================  ===============================================
Λ trans / rot        ``lam``              sliding surface ``sigma = e_dot + Lambda e``, 1/s
Λ1 floor trans/rot   ``lambda1_min``      floor ``Lambda_1,m`` of the adapted gain (3.34)
ε                    ``epsilon``          ``Lambda_2 = 2 epsilon Lambda_1`` (3.34)
μ scale              ``mu_scale``         the band ``mu = 4 mu_scale Lambda_1 T_e`` of (3.34)
Ω trans / rot        ``omega``            adaptation rate ``Omega_Lambda`` (3.34)
η trans / rot        ``eta``              growth rate of ``Lambda_1`` at the floor (3.34)
δ trans / rot        ``boundary_layer``   linear band around ``sigma = 0``, m/s, rad/s (0: off)
L differentiator     ``differentiator_L`` Lipschitz constant of Levant's differentiator
axial damping        ``axial_damping``    drum-mode damping injection, N s/m
λFC1, λFC2           ``friction_lambda1``, adaptation law (3.15) of the static-friction
                     ``friction_lambda2`` compensation (position mode), N m s/m per s; 1/s
===================  ===================  ===============================================

plus the tension reference (``lower``/``mean``/``upper``), the feed-forward switches (drum inertia,
friction) and the stretch compensation
and the friction-compensation switch as a dropdown and checkboxes.  A slider move sets
all axes of its group to the slider's value and sends the *whole* model (the service's ``PUT`` replaces it);
the service range-checks every value and returns what it applied, which the console
shows and puts back on the sliders.  The slider ranges lie inside the service's.

The sensitivity ``mu = 4 Lambda_1 T_e`` of (3.34) follows the adapted gain; the service
tunes it through the factor ``mu_scale`` (1: the thesis's band), and the console shows the
resulting ``mu`` read-only.  A slider whose field the service does not report (an older
service) is hidden, and its field is left out of the ``PUT``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = [
    "SliderSpec", "SLIDERS", "slider_values", "apply_slider", "slider_range", "mu", "same_gains",
    "ShownValues",
]  # fmt: skip


@dataclass(frozen=True)
class SliderSpec:
    """One gain slider.

    Attributes
    ----------
    key : identifier, ``field`` or ``field.trans`` / ``field.rot``
    label : what the GUI shows
    field : the :class:`server.api.GainsModel` field it sets
    axes : ``(first, stop)`` pose axes of a 6-vector field; ``None`` for a scalar
    lo, hi, step : slider range and step (inside the service's range)
    hint : tooltip (meaning and units)
    """

    key: str
    label: str
    field: str
    axes: tuple[int, int] | None
    lo: float
    hi: float
    step: float
    hint: str


def _pair(
    field: str, sym: str, lo: float, hi: float, step: float, hint: str
) -> tuple[SliderSpec, SliderSpec]:
    return (
        SliderSpec(f"{field}.trans", f"{sym} trans", field, (0, 3), lo, hi, step, f"{hint}; x, y, z"),
        SliderSpec(f"{field}.rot", f"{sym} rot", field, (3, 6), lo, hi, step, f"{hint}; roll, pitch, yaw"),
    )


SLIDERS: tuple[SliderSpec, ...] = (
    *_pair("lam", "Λ", 0.5, 100.0, 0.5, "sliding-surface weight Lambda, 1/s (3.32)"),
    *_pair("lambda1_min", "Λ1 floor", 0.5, 200.0, 0.5, "floor Lambda_1,m of the adapted gain (3.34)"),
    SliderSpec("epsilon", "ε", "epsilon", None, 0.05, 5.0, 0.05, "Lambda_2 = 2 epsilon Lambda_1 (3.34)"),
    SliderSpec(
        "mu_scale", "μ scale", "mu_scale", None, 0.1, 20.0, 0.1, "band mu = 4 mu_scale Lambda_1 T_e (3.34)"
    ),
    *_pair("omega", "Ω", 1.0, 10000.0, 1.0, "adaptation rate Omega_Lambda (3.34)"),
    *_pair("eta", "η", 0.1, 100.0, 0.1, "growth rate of Lambda_1 at its floor (3.34)"),
    *_pair("boundary_layer", "δ", 0.0, 1.0, 0.005, "linear band around sigma = 0, m/s or rad/s (0: off)"),
    SliderSpec(
        "differentiator_L",
        "L differentiator",
        "differentiator_L",
        None,
        1.0,
        10000.0,
        1.0,
        "Lipschitz constant of Levant's differentiator (3.29)",
    ),
    SliderSpec(
        "axial_damping",
        "axial damping",
        "axial_damping",
        None,
        0.0,
        2000.0,
        5.0,
        "drum-mode damping injection, N s/m",
    ),
    SliderSpec(
        "friction_lambda1",
        "λFC1 friction",
        "friction_lambda1",
        None,
        0.0,
        2000.0,
        1.0,
        "adaptation gain lambda_FC,1 of the static-friction estimate (3.15); position mode",
    ),
    SliderSpec(
        "friction_lambda2",
        "λFC2 friction",
        "friction_lambda2",
        None,
        0.0,
        200.0,
        0.5,
        "error weight lambda_FC,2 of (3.15), 1/s; position mode",
    ),
)
_BY_KEY = {s.key: s for s in SLIDERS}


def slider_values(gains: Mapping[str, Any]) -> dict[str, float]:
    """The slider positions of ``gains`` (a ``GET /gains`` body): a vector group shows
    the mean of its axes; sliders of fields ``gains`` lacks are left out."""
    out = {}
    for s in SLIDERS:
        if s.field not in gains:
            continue
        v = gains[s.field]
        if s.axes is None:
            out[s.key] = float(v)
        else:
            part = [float(x) for x in v[s.axes[0] : s.axes[1]]]
            out[s.key] = sum(part) / len(part)
    return out


def slider_range(spec: SliderSpec, value: float) -> tuple[float, float]:
    """The slider's ``(lo, hi)``, widened to include ``value`` (a gain set elsewhere may
    lie outside the console's default range)."""
    lo, hi = spec.lo, spec.hi
    if math.isfinite(value):
        lo, hi = min(lo, value), max(hi, value)
    return lo, hi


def apply_slider(gains: Mapping[str, Any], key: str, value: float) -> dict[str, Any]:
    """A copy of ``gains`` with slider ``key`` set to ``value`` (all axes of its group).

    Raises ``KeyError`` for an unknown slider; the value is not range-checked here --
    the service does that and says why it refuses."""
    s = _BY_KEY[key]
    out: dict[str, Any] = {k: (list(v) if isinstance(v, list) else v) for k, v in gains.items()}
    if s.axes is None:
        out[s.field] = float(value)
    else:
        vec = [float(x) for x in out[s.field]]
        for i in range(*s.axes):
            vec[i] = float(value)
        out[s.field] = vec
    return out


def same_gains(a: Mapping[str, Any] | None, b: Mapping[str, Any] | None, rel: float = 1e-9) -> bool:
    """Whether two gains bodies are equal (numbers to ``rel``)."""
    if a is None or b is None:
        return a is b
    if set(a) != set(b):
        return False
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, list) and isinstance(y, list):
            if len(x) != len(y) or not all(
                math.isclose(float(p), float(q), rel_tol=rel) for p, q in zip(x, y, strict=True)
            ):
                return False
        elif isinstance(x, bool) or isinstance(y, bool) or isinstance(x, str) or isinstance(y, str):
            if x != y:
                return False
        elif not math.isclose(float(x), float(y), rel_tol=rel):
            return False
    return True


def mu(lambda1: list[float], sample_time: float, scale: float = 1.0) -> list[float]:
    """The sensitivity ``mu = 4 scale Lambda_1 T_e`` of thesis (3.34) (``scale`` the
    service's ``mu_scale``) for the adapted gain ``lambda1`` (6,) and the control sample
    time ``T_e`` s."""
    return [4.0 * scale * float(x) * sample_time for x in lambda1]


class ShownValues:
    """What the console last knows each gain control to show, so that showing the service's
    gains never overwrites an operator's move that is still on its way.

    viser sets a control's value when the browser's message arrives and runs its callback
    later, on a thread pool; a worker that puts the applied gains back on the controls in
    between would overwrite the new value before the callback reads it, and the move would
    be lost (two quick arrow-key steps of a slider gave one).  So the callbacks
    :meth:`record` the value they read, and :meth:`show` writes a control only when it
    still shows what was recorded or written last; otherwise the operator has moved it,
    its callback follows and asks for the new value.
    """

    def __init__(self) -> None:
        self._last: dict[str, Any] = {}

    def record(self, key: str, value: Any) -> None:
        """The operator's value of control ``key``, as its callback read it."""
        self._last[key] = value

    def show(self, handle: Any, key: str, value: Any) -> bool:
        """Put ``value`` on ``handle`` (anything with a ``value`` attribute) unless it was moved
        since the last :meth:`record` or :meth:`show` of ``key``; whether it was written."""
        if key in self._last and handle.value != self._last[key]:
            return False
        handle.value = value
        self._last[key] = handle.value  # as the control holds it (a slider may round)
        return True
