"""Fixed-step classical Runge-Kutta (RK4) on the configuration manifold.

The state is a configuration ``q`` (size nq, on the manifold) plus a vector ``y`` (e.g. the
joint velocity and the estimates). The stages move ``q`` with ``pin.integrate`` along tangent
increments, so models with ``nq != nv`` (continuous joints stored as (cos, sin)) work:

.. math::  q_2 = q \\oplus \\tfrac{h}{2} k_1,\\ q_3 = q \\oplus \\tfrac{h}{2} k_2,\\
           q_4 = q \\oplus h k_3,\\quad q^+ = q \\oplus \\tfrac{h}{6}(k_1 + 2k_2 + 2k_3 + k_4)

For the joints visadapt supports (revolute, bounded or continuous) the configuration groups
are commutative, so this is the classical fourth-order method in joint angles.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin

from .._numerics.jit import compiled, kernel, numba_available

__all__ = ["rk4_step", "rk4_held_torque", "HeldTorqueRK4"]

Derivative = Callable[[float, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def rk4_step(model: pin.Model, f: Derivative, t: float, q: np.ndarray, y: np.ndarray, h: float,
             k1: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One RK4 step of ``dq = f_q(t, q, y)`` (tangent, size nv), ``dy = f_y(t, q, y)``.

    Args:
        model: Pinocchio model of ``q`` (for ``pin.integrate``).
        f: ``f(t, q, y) -> (f_q, f_y)``.
        t: time [s]; q: configuration (nq,); y: vector state; h: step [s].
        k1: ``f(t, q, y)`` if already evaluated (e.g. to record it).

    Returns:
        ``(q, y)`` at ``t + h`` (new arrays).
    """
    integrate = pin.integrate
    h2 = 0.5 * h
    a1, b1 = f(t, q, y) if k1 is None else k1
    a2, b2 = f(t + h2, integrate(model, q, h2 * a1), y + h2 * b1)
    a3, b3 = f(t + h2, integrate(model, q, h2 * a2), y + h2 * b2)
    a4, b4 = f(t + h, integrate(model, q, h * a3), y + h * b3)
    h6 = h / 6.0
    q_new = integrate(model, q, h6 * (a1 + 2.0 * (a2 + a3) + a4))
    y_new = y + h6 * (b1 + 2.0 * (b2 + b3) + b4)
    return q_new, y_new


def rk4_held_torque(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray,
                    tau: np.ndarray, h: float, n_steps: int,
                    vector_space: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``n_steps`` RK4 steps of the rigid-body dynamics under a constant torque (ZOH).

    ``dq = v``, ``dv = aba(q, v, tau)``; the lean inner loop of the sampled simulation
    (4 ABA calls per step, no closures). A plant calling it at every control period keeps a
    :class:`HeldTorqueRK4` instead (the same numbers, set up once).

    Args:
        model, data: the true model and a reusable data.
        q: configuration (nq,); v: joint velocity (nv,) [rad/s]; tau: held torque [N m].
        h: step [s]; n_steps: number of steps.
        vector_space: :func:`is_vector_space` of the model if known (None: evaluated here).

    Returns:
        ``(q, v)`` after ``n_steps * h`` seconds (new arrays).
    """
    return HeldTorqueRK4(model, data, vector_space)(q, v, tau, h, n_steps)


def _rk4_held_torque_plain(model, data, q, v, tau, h, n_steps):
    """:func:`rk4_held_torque` on any configuration manifold (``pin.integrate``), in numpy."""
    aba = pin.aba
    integrate = pin.integrate
    h2 = 0.5 * h
    h6 = h / 6.0
    for _ in range(n_steps):
        a1 = aba(model, data, q, v, tau)
        v2 = v + h2 * a1
        a2 = aba(model, data, integrate(model, q, h2 * v), v2, tau)
        v3 = v + h2 * a2
        a3 = aba(model, data, integrate(model, q, h2 * v2), v3, tau)
        v4 = v + h * a3
        a4 = aba(model, data, integrate(model, q, h * v3), v4, tau)
        q = integrate(model, q, h6 * (v + 2.0 * (v2 + v3) + v4))
        v = v + h6 * (a1 + 2.0 * (a2 + a3) + a4)
    return q, v


def is_vector_space(model: pin.Model) -> bool:
    """Whether ``pin.integrate(model, q, dv) == q + dv`` (every joint 1-DOF with nq == nv:
    revolute with limits, prismatic), so the RK4 stages can be formed without it."""
    return model.nq == model.nv and all(
        model.joints[j].nq == 1 and model.joints[j].nv == 1 for j in range(1, model.njoints))


@kernel
def _rk4_stage(stage, h, q, v, a, qs, vs, qacc, aacc, q_out, v_out):
    """One stage of the classical RK4 (see :func:`rk4_held_torque`), given the stage's
    acceleration ``a``: the next stage's (qs, vs) and the running weighted sums; stage 4
    writes the step's result into (q_out, v_out)."""
    n = q.shape[0]
    h2 = 0.5 * h
    for i in range(n):
        if stage == 1:
            qacc[i] = v[i]
            aacc[i] = a[i]
            qs[i] = q[i] + h2 * v[i]
            vs[i] = v[i] + h2 * a[i]
        elif stage == 2:
            qacc[i] += 2.0 * vs[i]
            aacc[i] += 2.0 * a[i]
            qs[i] = q[i] + h2 * vs[i]
            vs[i] = v[i] + h2 * a[i]
        elif stage == 3:
            qacc[i] += 2.0 * vs[i]
            aacc[i] += 2.0 * a[i]
            qs[i] = q[i] + h * vs[i]
            vs[i] = v[i] + h * a[i]
        else:
            q_out[i] = q[i] + (h / 6.0) * (qacc[i] + vs[i])
            v_out[i] = v[i] + (h / 6.0) * (aacc[i] + a[i])


@kernel
def rk4_stage_rows(stage, h, q, v, a, qs, vs, qacc, aacc, q_out, v_out):
    """:func:`_rk4_stage` for a batch: every argument but ``stage`` and ``h`` is (B, nv), one
    start per row, and each row is that start's stage (the same arithmetic, row by row)."""
    for b in range(q.shape[0]):
        _rk4_stage(stage, h, q[b], v[b], a[b], qs[b], vs[b], qacc[b], aacc[b], q_out[b],
                   v_out[b])


class HeldTorqueRK4:
    """:func:`rk4_held_torque` of one model and data, set up once for a plant that advances
    at every control period: ``rk4(q, v, tau, h, n_steps) -> (q, v)`` (new arrays).

    On a vector-space configuration with Numba (decided here, once) the stage sums are the
    compiled :func:`_rk4_stage` on buffers allocated here, called through the overload Numba
    loaded for their types (no type dispatch per call: 20 calls per 5 ms period); ``q``,
    ``v`` and ``tau`` are copied into the buffers, so the arithmetic and its inputs are those
    of the per-call version bit for bit. Otherwise the plain loop on the manifold.

    Args:
        model, data: the true model and a reusable data.
        vector_space: :func:`is_vector_space` of the model if known (None: evaluated here).
    """

    def __init__(self, model: pin.Model, data: pin.Data, vector_space: bool | None = None):
        self.model, self.data = model, data
        flat = is_vector_space(model) if vector_space is None else vector_space
        self.compiled = bool(flat) and numba_available()
        n = model.nv
        #: q, v, next q, next v, stage q, stage v, the two weighted sums, the torque
        self._buffers = tuple(np.empty(n) for _ in range(9))
        self._stage = None

    def _stage_call(self, args: tuple):
        """The compiled stage for the types of ``args`` (a first call through Numba's dispatch,
        which loads or compiles it): its overload's entry point, or the dispatcher when Numba
        keeps it under other types."""
        disp = compiled()["visadapt.sim.integrators"]._rk4_stage
        disp(*args)
        types = tuple(disp.typeof_pyval(a) for a in args)
        cres = disp.overloads.get(types)
        return disp if cres is None else cres.entry_point

    def __call__(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, h: float,
                 n_steps: int) -> tuple[np.ndarray, np.ndarray]:
        """``n_steps`` RK4 steps of ``h`` [s] from ``(q, v)`` [rad, rad/s] under ``tau`` [N m]."""
        model, data = self.model, self.data
        if not self.compiled:
            return _rk4_held_torque_plain(model, data, q, v, tau, h, n_steps)
        aba = pin.aba
        q0, v0, q1, v1, qs, vs, qacc, aacc, t = self._buffers
        q0[:], v0[:], t[:] = q, v, tau
        stage = self._stage
        if stage is None:  # (q0, v0 unchanged by stage 1)
            stage = self._stage = self._stage_call(
                (1, h, q0, v0, aba(model, data, q0, v0, t), qs, vs, qacc, aacc, q1, v1))
        (q, v), (q_new, v_new) = (q0, v0), (q1, v1)
        for _ in range(n_steps):
            stage(1, h, q, v, aba(model, data, q, v, t), qs, vs, qacc, aacc, q_new, v_new)
            stage(2, h, q, v, aba(model, data, qs, vs, t), qs, vs, qacc, aacc, q_new, v_new)
            stage(3, h, q, v, aba(model, data, qs, vs, t), qs, vs, qacc, aacc, q_new, v_new)
            stage(4, h, q, v, aba(model, data, qs, vs, t), qs, vs, qacc, aacc, q_new, v_new)
            (q, v), (q_new, v_new) = (q_new, v_new), (q, v)
        return q.copy(), v.copy()
