"""The safety supervisor: what stands between a law's command and the arm.

A law's proof (Theorem 1: ``V_dot <= 0`` along the closed loop) holds for the model it is
given; it says nothing about joint limits, a tracker that reports a wrong marker, a camera
that stops, or a torque step a real Franka answers with a reflex. The supervisor adds no
term to the law: it only chooses between the law's command and a SAFE command (zero joint
velocity, or a damping torque ``tau = g_hat(q) - D dq`` with ``g_hat`` the model's gravity
unless the robot compensates it itself), and limits what is sent. While it passes the law's
command unchanged the proof applies as it stands; a clipped or rate-limited command leaves
it (the loop reports it: ``clipped``), and the safe command ends the servoing until
:meth:`Supervisor.reset`.

It checks, per update:

* **Position**: the braking position ``q + dq |dq| / (2 a_brake)`` must stay at least
  ``margin`` [rad] inside the URDF's limits, else a latched stop. Velocity commands toward a
  limit are scaled down to ``sqrt(2 a_brake (d - margin))`` at a distance ``d`` [rad] from
  it, so the kinematic law slows to the margin instead of running into the stop.
* **Velocity**: ``|dq_i| <= velocity_i (1 + tolerance)`` [rad/s] (URDF), else a stop.
* **Effort**: torques clipped to ``effort_i`` [N m]; velocity commands to ``velocity_i``.
* **Torque rate**: ``|tau_k - tau_{k-1}| <= rate dt`` (Franka: 1000 N m/s); a torque step a
  new frame causes is spread over the next ticks (the command is smoothed between frames).
* **Stalls**: no update for ``lost_after`` [s] (the user's loop paused): a stop.
* **Frames**: each frame is gated against the prediction: points farther than ``gate_px``
  [px] from where the loop expected them are an outlier, dropped and counted; ``outlier_run``
  outliers in a row (the prediction, not the frame, is wrong) stop the arm. No good frame
  for ``lost_after`` [s] (the tracker lost the marker): a stop.

The state is a value (:class:`SupervisorState`, frozen): every call returns a new one.
"""

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..drivers.protocol import UnsupportedCommand
from ..errors import InputError, TrajectoryOutsideImage

__all__ = ["Limits", "Supervisor", "SupervisorState", "diverged_thresholds", "refuse_setup"]


@dataclass(frozen=True, eq=False)
class Limits:
    """Per-joint limits (nv,) of the arm, model joint order.

    Attributes:
        lower, upper: position limits [rad] (``-inf`` / ``inf``: none).
        velocity: [rad/s]; effort: [N m] (``inf``: none).
        torque_rate: the largest torque change per second [N m/s] (``inf``: none).
        margin: the clearance kept from a position limit [rad].
        brake: the deceleration assumed when braking [rad/s^2] (per joint).
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    torque_rate: float = math.inf
    margin: float = 0.05
    brake: np.ndarray | None = None

    @classmethod
    def from_model(cls, model, driver=None, margin: float = 0.05, brake: float = 5.0,
                   torque_rate: float | None = None) -> "Limits":
        """The URDF's limits (a Pinocchio model's ``lower/upperPositionLimit``,
        ``velocityLimit``, ``effortLimit``; non-positive or absurd values: none) and the
        driver's torque rate (its ``torque_rate`` [N m/s] attribute, if any)."""
        if model.nq != model.nv:
            raise InputError("the supervisor needs one angle per joint (nq == nv): a "
                             "continuous joint has no position limit; lock or bound it")

        def clean(a, big):
            a = np.array(a, dtype=float)
            a[~np.isfinite(a) | (np.abs(a) >= big)] = np.inf
            return a

        vel, eff = clean(model.velocityLimit, 1e6), clean(model.effortLimit, 1e6)
        vel[vel <= 0] = np.inf
        eff[eff <= 0] = np.inf
        hi = clean(model.upperPositionLimit, 1e6)
        lo = -clean(-np.array(model.lowerPositionLimit), 1e6)
        if torque_rate is None:
            torque_rate = float(getattr(driver, "torque_rate", math.inf))
        if not (margin >= 0 and brake > 0 and torque_rate > 0):
            raise InputError(f"limits: margin >= 0 [rad], brake > 0 [rad/s^2], torque_rate > 0 "
                             f"[N m/s]; got {margin!r}, {brake!r}, {torque_rate!r}")
        return cls(lo, hi, vel, eff, float(torque_rate), float(margin),
                   np.full(model.nv, float(brake)))


def diverged_thresholds(limits: Limits, width: float, height: float, n_points: int
                        ) -> tuple[float, float]:
    """``(max joint speed [rad/s], max image error [px])`` for
    :class:`~visadapt.errors.Diverged`: 1.5 times the norm of the velocity limits (the
    supervisor stops first, per joint, at the limit itself), and every point one image
    diagonal off its target."""
    v = limits.velocity[np.isfinite(limits.velocity)]
    speed = 1.5 * float(np.linalg.norm(v)) if v.size == limits.velocity.size else 50.0
    return speed, math.hypot(width, height) * math.sqrt(n_points)


class SupervisorState(NamedTuple):
    """The supervisor's state (a value: an immutable tuple; ``_replace`` makes the next).

    Attributes:
        stopped: why the arm was stopped (None: servoing). The stop is latched.
        last: the last command sent (nv,) [N m or rad/s]; t: its time [s].
        t_frame: the capture time of the last accepted frame [s].
        outliers: frames dropped as outliers so far; run: outliers in a row.
        limited: updates whose command the limits changed (clip, brake, rate).
    """

    stopped: str | None
    last: np.ndarray
    t: float
    t_frame: float
    outliers: int = 0
    run: int = 0
    limited: int = 0


class Supervisor:
    """Limits, a latched stop and frame gating for one arm (module docstring).

    Args:
        limits: :class:`Limits`; kind: "torque" or "velocity" (what is sent).
        gravity: ``gravity(q) -> (nv,)`` [N m], the model's gravity torque, added to the safe
            torque (None: the robot compensates gravity itself).
        damping: the safe torque's damping [N m s/rad] per joint (default: half the effort
            limit over the velocity limit, 20 N m s/rad where either is missing).
        gate_px: a frame point farther than this from the prediction is an outlier [px].
        outlier_run: this many outliers in a row stop the arm.
        lost_after: no accepted frame for this long stops the arm [s].
        tolerance: measured speeds may exceed the velocity limit by this fraction.
    """

    def __init__(self, limits: Limits, kind: str, *, gravity=None, damping=None,
                 gate_px: float = 40.0, outlier_run: int = 5, lost_after: float = 0.5,
                 tolerance: float = 0.1):
        if kind not in ("torque", "velocity"):
            raise InputError(f"supervisor kind {kind!r}: valid are 'torque', 'velocity'")
        if not (gate_px > 0 and outlier_run >= 1 and lost_after > 0 and tolerance >= 0):
            raise InputError("supervisor: gate_px > 0 [px], outlier_run >= 1, lost_after > 0 "
                             "[s], tolerance >= 0")
        self.limits, self.kind, self.gravity = limits, kind, gravity
        if damping is None:
            d = 0.5 * limits.effort / limits.velocity
            damping = np.where(np.isfinite(d) & (d > 0), d, 20.0)
        self.damping = np.broadcast_to(np.asarray(damping, dtype=float), limits.effort.shape)
        self.gate_px, self.outlier_run = float(gate_px), int(outlier_run)
        self.lost_after, self.tolerance = float(lost_after), float(tolerance)
        self._vmax = limits.velocity * (1.0 + self.tolerance)
        self._inv_2brake = 0.5 / limits.brake
        self._2brake = 2.0 * limits.brake
        self._gate2 = self.gate_px ** 2
        self._neg_cap = -(limits.effort if kind == "torque" else limits.velocity)
        self._cap = limits.effort if kind == "torque" else limits.velocity
        self._rated = math.isfinite(limits.torque_rate)
        self._rate = limits.torque_rate * (1.0 - 1e-12)  # [N m/s] (kept strictly within)
        self._lo = limits.lower + limits.margin
        self._hi = limits.upper - limits.margin
        # the allowed positions [lo, hi] as |q - centre| <= half [rad] (a one-sided limit: an
        # other side 1e6 rad away; none: half = inf), so one vector test checks both sides
        lo = np.where(np.isfinite(self._lo), self._lo, self._hi - 2e6)
        hi = np.where(np.isfinite(self._hi), self._hi, self._lo + 2e6)
        none = ~(np.isfinite(lo) & np.isfinite(hi))
        self._centre = np.where(none, 0.0, 0.5 * (lo + hi))
        self._half = np.where(none, np.inf, 0.5 * (hi - lo))
        n = limits.effort.size  # a scratch buffer: [braking position excess, speed excess]
        self._buf = np.empty(2 * n)
        self._pos, self._spd = self._buf[:n], self._buf[n:]

    # -- set-up --------------------------------------------------------------------------------
    def start(self, t: float, q: np.ndarray, last=None) -> SupervisorState:
        """A fresh state at time ``t`` [s] (the last command: the safe one at rest); refuses
        a start inside the margin of a limit."""
        bad = np.flatnonzero((q < self._lo) | (q > self._hi))
        if bad.size:
            i = int(bad[0])
            raise InputError(
                f"start: joint {i} at {q[i]:.4f} rad is within {self.limits.margin:g} rad of "
                f"its limits [{self.limits.lower[i]:.4f}, {self.limits.upper[i]:.4f}] (move "
                "it inside first)")
        last = self.safe(q, np.zeros(q.shape)) if last is None else np.array(last, dtype=float)
        return SupervisorState(None, last, float(t), float(t))

    def reset(self, state: SupervisorState, t: float, q: np.ndarray) -> SupervisorState:
        """Clear a latched stop at ``t`` [s] (the arm at rest at ``q`` [rad], inside its
        limits); keeps the counters."""
        fresh = self.start(t, q, state.last)
        return fresh._replace(outliers=state.outliers)

    # -- frames --------------------------------------------------------------------------------
    def frame(self, state: SupervisorState, t_cap: float, x, x_pred) -> tuple[bool, SupervisorState]:
        """Gate one frame ``x`` (2N,) [px] captured at ``t_cap`` [s] against the prediction
        ``x_pred`` (2N,) [px] (None: accept). Returns ``(accepted, state)``; NaN points (a
        lost marker) are neither accepted nor outliers."""
        x = np.asarray(x, dtype=float)
        if not math.isfinite(x.dot(x)):
            return False, state
        if x_pred is not None:
            d = x - x_pred
            d *= d
            if float((d[0::2] + d[1::2]).max()) > self._gate2:
                run = state.run + 1
                st = state._replace(outliers=state.outliers + 1, run=run)
                if run >= self.outlier_run and st.stopped is None:
                    st = st._replace(stopped=f"{run} frames in a row more than "
                                     f"{self.gate_px:g} px from the prediction")
                return False, st
        t_cap = float(t_cap)
        return True, state._replace(t_frame=t_cap if t_cap > state.t_frame else state.t_frame,
                                    run=0)

    # -- commands ------------------------------------------------------------------------------
    def check(self, state: SupervisorState, t: float, q, dq) -> SupervisorState:
        """The stop conditions of the measured state at ``t`` [s]: braking position within
        the margin, a joint faster than its limit, no frame or no update for
        ``lost_after`` (a stalled control loop: the robot has been without commands)."""
        if state.stopped is not None:
            return state
        pos, spd = self._pos, self._spd  # (one buffer: one max over both tests)
        np.abs(dq, out=spd)
        np.multiply(dq, spd, out=pos)
        pos *= self._inv_2brake
        pos += q  # the braking position
        pos -= self._centre
        np.abs(pos, out=pos)
        pos -= self._half  # > 0: within the margin of a limit
        spd -= self._vmax  # > 0: beyond the velocity limit
        if (self._buf.max() <= 0.0 and t - state.t <= self.lost_after
                and t - state.t_frame <= self.lost_after):
            return state  # (the fast path: every check passed; NaN fails it)
        ad = np.abs(dq)
        q_brake = dq * ad
        q_brake *= self._inv_2brake
        q_brake += q
        why = None
        out = np.flatnonzero((q_brake < self._lo) | (q_brake > self._hi))
        fast = np.flatnonzero(ad > self._vmax)
        if out.size:
            i = int(out[0])
            why = (f"joint {i} would brake to {q_brake[i]:.4f} rad, within "
                   f"{self.limits.margin:g} rad of its limits [{self.limits.lower[i]:.4f}, "
                   f"{self.limits.upper[i]:.4f}]")
        elif fast.size:
            i = int(fast[0])
            why = (f"joint {i} at {dq[i]:.3f} rad/s, beyond its velocity limit "
                   f"{self.limits.velocity[i]:.3f} rad/s")
        elif t - state.t > self.lost_after:
            why = f"no update for {t - state.t:.3f} s (the control loop stalled)"
        elif t - state.t_frame > self.lost_after:
            why = f"no good camera frame for {t - state.t_frame:.3f} s (tracker lost)"
        return state if why is None else state._replace(stopped=why)

    def stop(self, state: SupervisorState, reason: str) -> SupervisorState:
        """Latch a stop for ``reason`` (kept if one is latched already)."""
        return state if state.stopped is not None else state._replace(stopped=reason)

    def safe(self, q, dq) -> np.ndarray:
        """The safe command: zero velocity, or ``g_hat(q) - D dq`` [N m]."""
        if self.kind == "velocity":
            return np.zeros(np.shape(dq))
        tau = -self.damping * dq
        return tau + self.gravity(q) if self.gravity is not None else tau

    def command(self, state: SupervisorState, t: float, q, dq, cmd, *, clipped: bool = False
                ) -> tuple[np.ndarray, bool, SupervisorState]:
        """What to send at ``t`` [s] for the law's command ``cmd`` (nv,): the safe command
        once stopped (latched), else ``cmd`` within the limits (``clipped``: ``cmd`` is
        within the effort or velocity limits already, as the servo loop's is). Returns
        ``(sent, limited, state)`` (``limited``: what is sent is not the law's command);
        call :meth:`check` first."""
        law = cmd
        if state.stopped is not None or not math.isfinite(cmd.dot(cmd)):
            if state.stopped is None:
                state = state._replace(stopped="non-finite command from the law")
            cmd, clipped = self.safe(q, dq), False
        sent = cmd if clipped else np.minimum(np.maximum(cmd, self._neg_cap), self._cap)
        if self.kind == "velocity":  # brake only if v^2 / (2 a) > the nearest margin's distance
            near = self._pos
            np.subtract(q, self._centre, out=near)
            np.abs(near, out=near)
            near -= self._half  # (minus that distance)
            reach = self._spd
            np.multiply(sent, sent, out=reach)
            reach *= self._inv_2brake
            reach += near
            if reach.max() > 0.0:
                sent = self._brake_velocity(q, sent if sent is not law else sent.copy())
        elif self._rated:  # the torque rate: |sent - last| <= rate dt
            step, last = self._rate * max(t - state.t, 0.0), state.last
            d = sent - last
            np.abs(d, out=d)
            if d.max() > step:
                sent = np.minimum(np.maximum(sent, last - step), last + step)
        limited = sent is not law and not (sent == law).all()
        return sent, limited, SupervisorState(state.stopped, sent.copy() if sent is law else sent,
                                              float(t), state.t_frame, state.outliers, state.run,
                                              state.limited + limited)

    def _brake_velocity(self, q, v):
        """Scale each joint's speed toward a limit down to what brakes within the margin."""
        hi = self._hi - q
        lo = self._lo - q  # (negative inside)
        np.maximum(hi, 0.0, out=hi)
        np.minimum(lo, 0.0, out=lo)
        hi *= self._2brake
        lo *= -self._2brake
        np.sqrt(hi, out=hi)
        np.sqrt(lo, out=lo)
        np.maximum(v, -lo, out=v)
        return np.minimum(v, hi, out=v)


def refuse_setup(camera, *, target_points=None, marker_points=None, law_kind=None,
                 driver=None) -> None:
    """Refuse a set-up the arm cannot do, before anything moves.

    Args:
        camera: the NOMINAL :class:`~visadapt.camera.pinhole.PinholeCamera`.
        target_points: target image points (2N,) [px]: each must lie inside the image.
        marker_points: the marker's points in the base frame (N, 3) [m] at the start
            (the model's forward kinematics): the camera guess must see them (in front,
            inside the image), else the estimates start from a camera that cannot exist.
        law_kind: the law's command kind; driver: its ``command_kind`` must match.

    Raises:
        TrajectoryOutsideImage, InputError, UnsupportedCommand.
    """
    if target_points is not None:
        x = np.asarray(target_points, dtype=float).reshape(-1, 2)
        if not (np.isfinite(x).all() and camera.in_image(x).all()):
            raise TrajectoryOutsideImage(0.0, x.ravel(), camera.width, camera.height)
    if marker_points is not None:
        p = np.asarray(marker_points, dtype=float).reshape(-1, 3)
        z = np.asarray(camera.depth(p), dtype=float)
        if (z <= 0).any():
            raise InputError(f"the camera guess does not see the marker: point "
                             f"{int(np.argmin(z))} is {-float(z.min()):.3f} m behind it (check "
                             "the camera pose: base frame, looking at the marker)")
        x = camera.project(p)
        if not camera.in_image(x).all():
            raise InputError(f"the camera guess does not see the marker: it projects to "
                             f"{np.round(x, 1).tolist()} px, outside the {camera.width:g} x "
                             f"{camera.height:g} image (check the camera pose and intrinsics)")
    if law_kind is not None and driver is not None and driver.command_kind != law_kind:
        raise UnsupportedCommand(law_kind, driver.command_kind,
                                 getattr(driver, "name", type(driver).__name__))
