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

__all__ = ["rk4_step", "rk4_held_torque"]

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
                    tau: np.ndarray, h: float, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """``n_steps`` RK4 steps of the rigid-body dynamics under a constant torque (ZOH).

    ``dq = v``, ``dv = aba(q, v, tau)``; the lean inner loop of the sampled simulation
    (4 ABA calls per step, no closures).

    Args:
        model, data: the true model and a reusable data.
        q: configuration (nq,); v: joint velocity (nv,) [rad/s]; tau: held torque [N m].
        h: step [s]; n_steps: number of steps.

    Returns:
        ``(q, v)`` after ``n_steps * h`` seconds (new arrays).
    """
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
