"""A position-controlled joint drive executing velocity commands: the MuJoCo plant's lagging servo.

What a real arm's drive does with a velocity command u (nv,) [rad/s] (``speedj``): it filters
u into a reference velocity through its first-order lag T [s],

    T dv_ref/dt + v_ref = u,                                                         (S1)

integrates v_ref into a position reference q_ref, and tracks q_ref with a stiff
computed-torque PD position loop (equivalently a PI loop on the velocity), the reference's
acceleration fed forward:

    tau = M(q) (dv_ref/dt + K_v (v_ref - dq) + K_p (q_ref - q)) + bias(q, dq).       (S2)

On the arm's rigid-body model (``bias = C(q, dq) dq + g(q)``, both cancelled) the tracking
error p = q_ref - q obeys ``p'' + K_v p' + K_p p = M^-1 tau_d``, tau_d what the model lacks
(viscous damping, dry friction: torques the loop does not cancel). Without tau_d and from
p = p' = 0, dq = v_ref: the arm's velocity response to u is the lag (S1) exactly. Under a
constant tau_d (dry friction in a steady motion, damping at a steady velocity) p settles at
``(K_p M)^-1 tau_d`` and the velocity error p' goes to 0: the integral action a proportional
velocity loop ``tau = M (u - dq) / T + bias`` lacks (that loop holds a joint of friction f at
rest while ``|u| < T f / M_jj``).

Gains, derived from T and the integrator step h (nothing tuned): critically damped,
``K_v = 2 w`` [1/s], ``K_p = w^2`` [1/s^2] (a double pole at -w), with the bandwidth

    w = min(10 / T, 0.1 / h)                                                         (S3)

* ``10 / T``: the loop a decade faster than the lag, so that the lag is the response the law
  sees (a disturbance's tracking error settles within about 6 / w = 0.6 T);
* ``0.1 / h``: the loop is computed at the start of every step h and its torque held over
  it; that sampled PD loop on a double integrator is stable for ``w h < 1`` (a pole at -1 at
  ``w h = 1``) and within a few per cent of the continuous loop at ``w h = 0.1`` (poles 0.920
  and 0.875 against ``e^-0.1 = 0.905``). It binds only for T < 100 h; the frictionless
  response is then still (S1), the disturbances' rejection slower.

T = 0.2 s at h = 1 ms: w = 50 /s, K_v = 100 /s, K_p = 2500 /s^2.

Discrete at the step h: (S1) is integrated exactly under the held u (``v_ref - u`` decays by
``e^(-h/T)`` per step); the feedforward is the reference's mean acceleration over the step,
``(v_ref(t + h) - v_ref(t)) / h``, so that the held acceleration takes dq to v_ref(t + h);
q_ref - q accumulates the reference's exact displacement over the step minus the arm's.

What it does to the kinematic law's proof: the servo lead (docs/robust.md, "Servo lead")
assumes the first-order lag with the declared T; on the arm's model this drive is that lag
exactly, and a disturbance adds to ``s = dq - dq_r`` the decaying -p' (a step change of
tau_d: ``M^-1 tau_d t e^(-w t)``, square integrable), so Remark 2's assumption still holds.

State: :attr:`LaggedDrive.v_ref` and :attr:`LaggedDrive.position_error` (q_ref - q) [rad/s,
rad], (nv,) each in the plant's joint order. :meth:`LaggedDrive.reset` sets them to
``v_ref = dq, q_ref = q``: the drive in steady state at the arm's velocity.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError, InvalidTiming

__all__ = ["BANDWIDTH_PER_LAG", "BANDWIDTH_PER_STEP", "LaggedDrive", "drive_bandwidth"]

#: w T of (S3): the inner loop a decade above the lag's corner 1 / T
BANDWIDTH_PER_LAG = 10.0
#: w h of (S3): a tenth of the sampled loop's stability limit w h = 1
BANDWIDTH_PER_STEP = 0.1


def drive_bandwidth(time_constant: float, step: float) -> float:
    """The inner loop's bandwidth w [1/s] of (S3) for the lag T = ``time_constant`` [s] at the
    integrator step h = ``step`` [s]."""
    return min(BANDWIDTH_PER_LAG / time_constant, BANDWIDTH_PER_STEP / step)


class LaggedDrive:
    """The drive of (S1)-(S3) (module docstring) on ``nv`` joints: lag ``time_constant`` T [s]
    (> 0), integrator step ``step`` h [s] (0 < h <= T).

    Per step under the command set by :meth:`hold`: :meth:`acceleration` gives the joint
    acceleration (S2) asks for over the next step (the plant applies ``M`` times it plus the
    bias forces), :meth:`advance` moves the reference over that step. Both are one linear
    map of the state rows ``(v_ref, dq, q_ref - q)`` (the joint velocity a scratch row) with
    the command's share computed once per :meth:`hold`."""

    def __init__(self, nv: int, time_constant: float, step: float):
        T, h = float(time_constant), float(step)
        if not (math.isfinite(T) and T > 0):
            raise InputError(f"servo time constant must be > 0 s for a lagging drive, got {time_constant!r}")
        if not (math.isfinite(h) and 0 < h <= T):
            raise InvalidTiming(f"integrator step {step!r} s must be in (0, T = {T} s]")
        self.time_constant, self.step = T, h
        w = drive_bandwidth(T, h)
        self.bandwidth, self.k_v, self.k_p = w, 2.0 * w, w * w
        self.decay = d = math.exp(-h / T)
        ff = (1.0 - d) / h  # the reference's mean acceleration per unit of (u - v_ref) [1/s]
        mean = T * (1.0 - d)  # its displacement over the step per unit of (v_ref - u) [s]
        # acceleration = ff (u - v) + k_v (v - dq) + k_p p: the rows (v, dq, p) times these
        self._gains = np.array([self.k_v - ff, -self.k_v, self.k_p])
        # one step: v <- d v + (1 - d) u, p <- p + mean v + (h - mean) u - displacement
        self._step_map = np.array([[d, 0.0, 0.0], [0.0, 0.0, 0.0], [mean, 0.0, 1.0]])
        self._per_u = np.array([[ff], [1.0 - d], [0.0], [h - mean]])  # the command's shares
        self._x = np.zeros((3, int(nv)))
        self._u_terms = np.zeros((4, int(nv)))  # the command's shares of both maps
        self._accel_u, self._shift = self._u_terms[0], self._u_terms[1:]

    @property
    def v_ref(self) -> np.ndarray:
        """The reference velocity [rad/s] (nv,) (a view of the state)."""
        return self._x[0]

    @property
    def position_error(self) -> np.ndarray:
        """``q_ref - q`` [rad] (nv,) (a view of the state)."""
        return self._x[2]

    def reset(self, dq: np.ndarray) -> None:
        """The drive in steady state at the joint velocity ``dq`` (nv,) [rad/s]: ``v_ref = dq``,
        no position error."""
        self._x[0] = dq
        self._x[2] = 0.0

    def hold(self, command: np.ndarray) -> None:
        """Hold the velocity command u (nv,) [rad/s] for the following steps."""
        np.multiply(self._per_u, command, out=self._u_terms)

    def acceleration(self, dq: np.ndarray) -> np.ndarray:
        """The joint acceleration [rad/s^2] (S2) asks for over the next step at the joint
        velocity ``dq`` (nv,) [rad/s]."""
        self._x[1] = dq
        return self._gains @ self._x + self._accel_u

    def advance(self, displacement: np.ndarray) -> None:
        """After a step h in which the joints moved by ``displacement`` (nv,) [rad]: the
        reference's exact step of (S1) and the position error's."""
        x = self._step_map @ self._x
        x += self._shift
        x[2] -= displacement
        self._x = x
