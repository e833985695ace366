"""The REST API (FastAPI, served by uvicorn): state, robot, trajectories, gains, modes, e-stop.

Every mutating endpoint needs ``Authorization: Bearer <token>`` (the token ``cdpr serve``
prints at its first start) -- except ``POST /estop``: anyone who can reach the service
may stop the robot, no one without the token may move it.  Request bodies are strict
(unknown fields and strings for numbers are rejected with 422).  The OpenAPI schema is
at ``/openapi.json``, the interactive documentation at ``/docs``.
"""

from __future__ import annotations

import asyncio
import math
import secrets
from dataclasses import replace
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import Depends, FastAPI, HTTPException, Query, WebSocket, WebSocketDisconnect, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import BaseModel, ConfigDict, Field

from cdpr.telemetry import StateMessage
from controllers.friction import FrictionCompensationGains
from controllers.smc import ASTSMCGains
from controllers.stack import StackGains, check_gains_for
from controllers.tension import Reference
from server.service import Service, ServiceError, gains_to_dict
from server.trajectories import Limits, TrajectoryError, TrajectoryRequest

__all__ = ["create_app", "GainsModel", "ModeModel"]

_Six = Annotated[list[Annotated[float, Field(gt=0, le=1e5)]], Field(min_length=6, max_length=6)]
_SixOrZero = Annotated[list[Annotated[float, Field(ge=0, le=100)]], Field(min_length=6, max_length=6)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class GainsModel(_Strict):
    """The tunable gains (units as :class:`controllers.smc.ASTSMCGains` and
    :class:`controllers.stack.StackGains`); every value finite and range-checked."""

    lam: _Six = Field(description="sliding-surface weights Lambda, 1/s (6)")
    lambda1_min: _Six = Field(description="floor of the adaptive gain Lambda1 (6)")
    epsilon: float = Field(gt=0, le=10, description="Lambda2 = 2 epsilon Lambda1")
    mu_scale: float = Field(default=1.0, gt=0, le=100, description="band mu = 4 mu_scale Lambda1 T_e")
    omega: _Six = Field(description="adaptation rate Omega (6)")
    eta: _Six = Field(description="growth rate at the floor (6)")
    boundary_layer: _SixOrZero = Field(
        default_factory=lambda: [0.0] * 6,
        description="half width of the linear band around sigma = 0, m/s and rad/s (6); 0: the thesis's law",
    )
    differentiator_L: float = Field(gt=0, le=1e6, description="differentiator Lipschitz constant L")
    axial_damping: float = Field(ge=0, le=1e4, description="drum-mode damping, N s/m")
    tension_reference: Literal["lower", "mean", "upper"] = "mean"
    drum_inertia: bool = False
    stretch_compensation: bool = False
    friction_feedforward: bool = Field(
        default=False,
        description="drivetrain friction at the reference speed (torque mode); needs effects.friction",
    )
    friction_compensation: bool = Field(
        default=False, description="adaptive static-friction compensation (3.14)-(3.15), position mode only"
    )
    friction_lambda1: float = Field(default=50.0, ge=0, le=1e4, description="lambda_FC,1 of (3.15)")
    friction_lambda2: float = Field(default=45.0, ge=0, le=1e3, description="lambda_FC,2 of (3.15), 1/s")

    def to_gains(self, current: StackGains) -> StackGains:
        """The :class:`StackGains` these values give (output mode kept from ``current``)."""
        a = ASTSMCGains(
            lam=np.asarray(self.lam), lambda1_min=np.asarray(self.lambda1_min), epsilon=self.epsilon,
            omega=np.asarray(self.omega), eta=np.asarray(self.eta), sample_time=current.astsmc.sample_time,
            mu_scale=self.mu_scale, boundary_layer=np.asarray(self.boundary_layer),
        )  # fmt: skip
        return StackGains(
            astsmc=a, differentiator_L=self.differentiator_L,
            tension_reference=Reference(self.tension_reference), output=current.output,
            fk_residual_tol=current.fk_residual_tol, axial_damping=self.axial_damping,
            drum_inertia=self.drum_inertia, stretch_compensation=self.stretch_compensation,
            friction_feedforward=self.friction_feedforward, friction_width=current.friction_width,
            stretch_filter=current.stretch_filter, stretch_feedforward=current.stretch_feedforward,
            friction=replace(current.friction or FrictionCompensationGains(), lambda1=self.friction_lambda1,
                             lambda2=self.friction_lambda2) if self.friction_compensation else None,
        )  # fmt: skip


class ModeModel(_Strict):
    """``lifecycle``: ``active`` (commands flow), ``inactive`` (drives hold), ``reset``
    (leave a fault, after the e-stop is withdrawn); ``output``: ``torque`` or ``position``."""

    lifecycle: Literal["active", "inactive", "reset"] | None = None
    output: Literal["torque", "position"] | None = None


class FaultModel(_Strict):
    """A fault for the simulated robot (HIL tests): a drive fault (``stale``, ``dropped``,
    ``frozen_encoder``, ``encoder_spike``, ``slack_cable``, ``broken_cable``,
    ``torque_saturation``; see :class:`drivers.simulated.Fault`) or a service fault
    (``estimator_nan``: the pose estimate is NaN; ``overrun``: cycles take ``magnitude``
    periods)."""

    kind: Literal[
        "stale", "dropped", "frozen_encoder", "encoder_spike", "slack_cable", "broken_cable",
        "torque_saturation", "estimator_nan", "overrun",
    ]  # fmt: skip
    axis: int | None = Field(default=None, ge=0, le=63)
    delay: float = Field(default=0.0, ge=0, le=3600, description="s from the next cycle")
    duration: float | None = Field(default=None, gt=0, le=3600, description="s; None: for ever")
    magnitude: float = Field(default=0.0, ge=-10, le=1e4)


class TrajectoryInfo(BaseModel):
    """A stored trajectory."""

    id: int
    name: str
    duration: float
    start_pose: list[float]
    end_pose: list[float]
    kind: str | None = None


class Accepted(BaseModel):
    """A command queued for the next cycle boundary."""

    accepted: bool = True
    detail: str


class ErrorModel(BaseModel):
    """An error: ``detail`` says what is wrong."""

    detail: str


_ERR: dict[int | str, dict[str, Any]] = {
    401: {"model": ErrorModel, "description": "missing or wrong bearer token"},
    409: {"model": ErrorModel, "description": "not possible in the present state"},
    404: {"model": ErrorModel, "description": "no such item"},
    422: {"model": ErrorModel, "description": "the request is invalid (the reason is in detail)"},
    503: {"model": ErrorModel, "description": "not available yet"},
}


def _resp(*codes: int) -> dict[int | str, dict[str, Any]]:
    """The documented error responses ``codes`` of an endpoint."""
    return {c: _ERR[c] for c in codes}


def create_app(service: Service, token: str) -> FastAPI:
    """The FastAPI application of ``service``; mutating endpoints need ``token``."""
    app = FastAPI(
        title="cdpr service",
        version="1",
        description="REST interface of the cable-robot service (units SI, angles in rad).",
    )
    bearer = HTTPBearer(auto_error=False)

    # (a default, not an Annotated hint: the hints of this module are strings, evaluated in
    # the module's namespace, where the local ``bearer`` does not exist)
    def auth(cred: HTTPAuthorizationCredentials | None = Depends(bearer)) -> None:  # noqa: B008
        if cred is None or not secrets.compare_digest(cred.credentials.encode(), token.encode()):
            raise HTTPException(status.HTTP_401_UNAUTHORIZED, "missing or wrong bearer token",
                                headers={"WWW-Authenticate": "Bearer"})  # fmt: skip

    Auth = Depends(auth)

    @app.exception_handler(ServiceError)
    async def _service_error(_: Any, exc: ServiceError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=exc.status)

    @app.exception_handler(RequestValidationError)
    async def _invalid(_: Any, exc: RequestValidationError) -> JSONResponse:
        # one readable sentence (the documented ErrorModel), not FastAPI's error list
        parts = []
        for e in exc.errors():
            loc = ".".join(str(x) for x in e.get("loc", ()) if x != "body")
            parts.append(f"{loc}: {e.get('msg', 'invalid')}" if loc else str(e.get("msg", "invalid")))
        return JSONResponse({"detail": "; ".join(parts) or "invalid request"}, status_code=422)

    @app.get("/state", response_model=None, responses=_resp(503))
    def get_state() -> dict[str, Any]:
        """The latest state (:mod:`cdpr.telemetry` message, version 1)."""
        msg = service.state()
        if msg is None:
            raise HTTPException(503, "no state yet")
        return msg.to_dict()

    @app.get("/robot")
    def get_robot() -> dict[str, Any]:
        """The robot file in use."""
        return dict(service.robot.model_dump(mode="json"))

    @app.post("/trajectories", status_code=201, response_model=TrajectoryInfo, dependencies=[Auth],
              responses=_resp(401, 422))  # fmt: skip
    def post_trajectory(req: TrajectoryRequest) -> dict[str, Any]:
        """Validate and store a trajectory (it does not move anything yet)."""
        try:
            traj = req.build(service.robot, Limits.for_robot(service.robot))
        except TrajectoryError as exc:
            raise HTTPException(422, f"{exc.limit}: {exc}") from exc
        return service.add_trajectory(traj, req.name, req.model_dump())

    @app.get("/trajectories", response_model=list[TrajectoryInfo])
    def list_trajectories() -> list[dict[str, Any]]:
        """The stored trajectories."""
        return list(service.trajectories.values())

    @app.post("/trajectories/{tid}/start", status_code=202, response_model=Accepted, dependencies=[Auth],
              responses=_resp(401, 404, 409, 422))  # fmt: skip
    def start_trajectory(tid: int) -> Accepted:
        """Start a stored trajectory at the next cycle (it must begin at the platform's pose)."""
        service.start_trajectory(tid)
        return Accepted(detail=f"trajectory {tid} starts at the next cycle")

    @app.post("/stop", status_code=202, response_model=Accepted, dependencies=[Auth], responses=_resp(401))
    def stop() -> Accepted:
        """Drop the running trajectory; hold the present pose."""
        service.stop_motion()
        return Accepted(detail="holding the present pose from the next cycle")

    @app.post("/estop", status_code=202, response_model=Accepted)
    def estop() -> Accepted:
        """E-stop: drives deactivated within two cycles; the loop stays in fault until
        ``PUT /mode {"lifecycle": "reset"}``.  No token needed."""
        service.estop()
        return Accepted(detail="e-stop: drives deactivated in the next cycle")

    @app.post("/sim/faults", status_code=202, response_model=Accepted, dependencies=[Auth],
              responses=_resp(401, 422))  # fmt: skip
    def post_fault(fault: FaultModel) -> Accepted:
        """Inject a fault into the simulated robot (refused, as an event, on real drives)."""
        if fault.kind not in ("dropped", "estimator_nan", "overrun") and fault.axis is None:
            raise HTTPException(422, f"fault {fault.kind} needs an axis")
        if fault.axis is not None and fault.axis >= service.robot.m:
            raise HTTPException(422, f"axis must be < {service.robot.m}")
        service.inject_fault(fault.model_dump())
        return Accepted(detail=f"{fault.kind} injected at the next cycle")

    @app.get("/gains", response_model=GainsModel)
    def get_gains() -> dict[str, Any]:
        """The gains in use."""
        d = gains_to_dict(service.gains)
        d.pop("output")
        return d

    @app.put("/gains", response_model=GainsModel, dependencies=[Auth], responses=_resp(401, 422))
    def put_gains(g: GainsModel) -> dict[str, Any]:
        """New gains, applied at the next cycle boundary."""
        try:
            new = g.to_gains(service.gains)
            check_gains_for(service.robot, new)
        except ValueError as exc:
            raise HTTPException(422, str(exc)) from exc
        service.set_gains(new)
        return g.model_dump()

    @app.put("/mode", status_code=202, response_model=Accepted, dependencies=[Auth],
             responses=_resp(401, 422))  # fmt: skip
    def put_mode(mode: ModeModel) -> Accepted:
        """Change the lifecycle and/or the output mode at the next cycle boundary."""
        if mode.lifecycle is None and mode.output is None:
            raise HTTPException(422, "give lifecycle and/or output")
        service.set_mode(mode.lifecycle, mode.output)
        return Accepted(detail=f"mode change queued: {mode.model_dump(exclude_none=True)}")

    @app.get("/events", responses=_resp(422))
    def get_events(since: Annotated[int, Query(ge=0)] = 0, limit: Annotated[int, Query(ge=1, le=10000)] = 1000
                   ) -> list[dict[str, Any]]:  # fmt: skip
        """Events with ``seq > since`` (lifecycle, violations, trajectories), oldest first."""
        evs = [e for e in list(service.events) if e["seq"] > since]
        return [_clean(e) for e in evs[:limit]]

    @app.get("/recordings")
    def get_recordings() -> list[dict[str, Any]]:
        """The recordings in the service's record directory."""
        return service.recordings()

    @app.websocket("/ws/state")
    async def ws_state(ws: WebSocket, rate: float = 30.0) -> None:
        """Live state messages (JSON, :mod:`cdpr.telemetry` v1) at ``rate`` Hz (<= 100)."""
        await ws.accept()
        period = 1.0 / min(max(rate, 1.0), 100.0)
        try:
            while True:
                msg: StateMessage | None = service.state()
                if msg is not None:
                    await ws.send_json(msg.to_dict())
                await asyncio.sleep(period)
        except (WebSocketDisconnect, RuntimeError):
            return

    return app


def _clean(e: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in e.items():
        if isinstance(v, float) and not math.isfinite(v):
            out[k] = None
        elif isinstance(v, np.generic):
            out[k] = v.item()
        else:
            out[k] = v
    return out
