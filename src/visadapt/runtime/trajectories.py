"""Desired image trajectories ``x_d(t)`` with analytic derivatives.

A trajectory is a small callable: ``traj(t) -> (x_d, dx_d, ddx_d)``, each of shape ``(2N,)``
(``N`` feature points stacked as ``[u_1, v_1, u_2, v_2, ...]``) in [px], [px/s], [px/s^2].
Every trajectory here has exact derivatives; :func:`from_callable` wraps a user function.

* :class:`PaperCircle`: the paper's ``x_d = [53 + 21 cos(pi t/3), 79 + 21 sin(pi t/3)]``.
* :class:`Ellipse` / :class:`Circle`: one closed curve per feature point, or one set of
  offsets shared by all points (a rigid translation of the whole pattern).
* :class:`Constant`: a fixed image point (regulation).
* :class:`MinimumJerk`: point to point with the quintic ``10 s^3 - 15 s^4 + 6 s^5``, then holds.
* :class:`Stacked`: one trajectory per feature point (or group of points).
* :class:`Blend`: leaves a start image point at rest and merges into another trajectory over
  ``duration`` with a C^2 quintic blend (exact derivatives); the robust start of a run.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable, Sequence

import numpy as np

from ..errors import InputError, InvalidTiming, NonFiniteInput, ShapeError, TrajectoryOutsideImage

__all__ = ["Trajectory", "PaperCircle", "Ellipse", "Circle", "Constant", "MinimumJerk", "Stacked",
           "Blend", "CallableTrajectory", "from_callable", "check_in_image", "quintic"]

TrajectoryPoint = tuple[np.ndarray, np.ndarray, np.ndarray]


def quintic(s: float) -> tuple[float, float, float]:
    """The C^2 smooth step ``p(s) = 10 s^3 - 15 s^4 + 6 s^5`` and its first two derivatives.

    ``p(0) = 0, p(1) = 1`` and ``p', p''`` vanish at both ends. ``s`` (dimensionless, a
    fraction of the motion's duration) is clipped to [0, 1].
    """
    if s <= 0.0:
        return 0.0, 0.0, 0.0
    if s >= 1.0:
        return 1.0, 0.0, 0.0
    s2 = s * s
    p = s2 * s * (10.0 + s * (-15.0 + 6.0 * s))
    dp = 30.0 * s2 * (1.0 - s) ** 2
    ddp = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s)
    return p, dp, ddp


def _points(value, name: str) -> np.ndarray:
    """An image point ``(2,)``, a stack ``(2N,)`` or ``(N, 2)`` -> finite ``(N, 2)`` array."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 1 and arr.shape[0] % 2 == 0 and arr.shape[0] > 0:
        arr = arr.reshape(-1, 2)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 1:
        raise ShapeError(name, (-1, 2), np.shape(value))
    if not np.all(np.isfinite(arr)):
        raise NonFiniteInput(name)
    return arr


def _positive(value, name: str) -> float:
    v = float(value)
    if not (np.isfinite(v) and v > 0):
        raise InvalidTiming(f"'{name}' must be a positive finite number of seconds, got {value!r}")
    return v


class Trajectory(abc.ABC):
    """Base class: ``traj(t) -> (x_d, dx_d, ddx_d)``, each ``(2N,)`` [px, px/s, px/s^2].

    Attributes:
        size: 2N, the length of the stacked image vector.
    """

    size: int

    @property
    def n_points(self) -> int:
        """Number N of feature points."""
        return self.size // 2

    @abc.abstractmethod
    def __call__(self, t: float) -> TrajectoryPoint:
        """``(x_d, dx_d, ddx_d)`` at time t [s]."""

    def position(self, t: float) -> np.ndarray:
        """``x_d(t)`` only [px]."""
        return self(t)[0]

    def sample(self, times) -> TrajectoryPoint:
        """Evaluate at many times: three arrays ``(len(times), 2N)``."""
        times = np.asarray(times, dtype=float).ravel()
        out = np.empty((3, times.size, self.size))
        for i, t in enumerate(times):
            out[0, i], out[1, i], out[2, i] = self(float(t))
        return out[0], out[1], out[2]


class Ellipse(Trajectory):
    """Each feature point runs an axis-aligned ellipse.

    .. math::  x_{d,i}(t) = c_i + [a_i \\cos(\\omega t + \\phi_i),\\;
               b_i \\sin(\\omega t + \\phi_i)],\\quad \\omega = 2\\pi / T

    Args:
        center: centre per point ``(N, 2)`` (or stacked ``(2N,)``; ``(2,)`` for one point) [px].
        radii: ``(a, b)`` semi-axes [px]: a scalar, ``(2,)`` shared by all points, or ``(N, 2)``.
        period: T [s]; the motion is counter-clockwise in (u, v) for T > 0.
        phase: phi [rad], a scalar or one per point ``(N,)``.
    """

    def __init__(self, center, radii, period: float, phase=0.0):
        self.center = _points(center, "center")
        n = self.center.shape[0]
        radii = np.asarray(radii, dtype=float)
        if radii.ndim == 0:
            radii = np.full((n, 2), float(radii))
        try:
            self.radii = np.broadcast_to(radii, (n, 2)).astype(float)
        except ValueError:
            raise ShapeError("radii", (n, 2), radii.shape) from None
        phase = np.asarray(phase, dtype=float)
        try:
            self.phase = np.broadcast_to(phase, (n,)).astype(float)
        except ValueError:
            raise ShapeError("phase", (n,), phase.shape) from None
        if not (np.all(np.isfinite(self.radii)) and np.all(np.isfinite(self.phase))):
            raise NonFiniteInput("radii/phase")
        self.period = _positive(period, "period")
        self.omega = 2.0 * np.pi / self.period
        self.size = 2 * n
        self._c = self.center.ravel()
        self._a = self.radii[:, 0]
        self._b = self.radii[:, 1]
        # one phase for all points (the usual case): offset = cos * A + sin * B, scalar trig
        self._shared = bool(np.all(self.phase == self.phase[0]))
        self._A = np.zeros(self.size)
        self._A[0::2] = self._a
        self._B = np.zeros(self.size)
        self._B[1::2] = self._b

    def __call__(self, t: float) -> TrajectoryPoint:
        w = self.omega
        if self._shared:  # ~3x cheaper: this runs at every control period
            ang = w * t + float(self.phase[0])
            c, s = math.cos(ang), math.sin(ang)
            off = c * self._A + s * self._B
            return self._c + off, (w * c) * self._B - (w * s) * self._A, -(w * w) * off
        ang = w * t + self.phase
        c, s = np.cos(ang), np.sin(ang)
        off = np.empty(self.size)
        off[0::2] = self._a * c
        off[1::2] = self._b * s
        vel = np.empty(self.size)
        vel[0::2] = -w * self._a * s
        vel[1::2] = w * self._b * c
        return self._c + off, vel, -(w * w) * off

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(center={self.center.tolist()}, "
                f"radii={self.radii.tolist()}, period={self.period}, phase={self.phase.tolist()})")


class Circle(Ellipse):
    """A circle of ``radius`` [px] (scalar or one per point) around each centre.

    See :class:`Ellipse` for the arguments.
    """

    def __init__(self, center, radius, period: float, phase=0.0):
        radius = np.asarray(radius, dtype=float)
        super().__init__(center, radius[..., None] * np.ones(2), period, phase)


class PaperCircle(Circle):
    """The paper's desired trajectory: ``x_d = [53 + 21 cos(pi t/3), 79 + 21 sin(pi t/3)]`` px."""

    def __init__(self):
        super().__init__((53.0, 79.0), 21.0, 6.0)

    def __repr__(self) -> str:
        return "PaperCircle()"


class Constant(Trajectory):
    """A fixed image point ``x`` ``(2N,)`` or ``(N, 2)`` [px] (zero velocity)."""

    def __init__(self, x):
        self.x = _points(x, "x").ravel()
        self.size = self.x.size
        self._zero = np.zeros(self.size)

    def __call__(self, t: float) -> TrajectoryPoint:
        return self.x.copy(), self._zero.copy(), self._zero.copy()


class MinimumJerk(Trajectory):
    """Point to point from ``x_start`` to ``x_goal`` [px] in ``duration`` [s], starting at ``t0``.

    .. math::  x_d = x_s + (x_g - x_s)\\,p(s),\\quad s = (t - t_0)/T,\\quad
               p(s) = 10 s^3 - 15 s^4 + 6 s^5

    Holds ``x_start`` before ``t0`` and ``x_goal`` after ``t0 + duration``; velocity and
    acceleration are zero at both ends (C^2).
    """

    def __init__(self, x_start, x_goal, duration: float, t0: float = 0.0):
        self.x_start = _points(x_start, "x_start").ravel()
        self.x_goal = _points(x_goal, "x_goal").ravel()
        if self.x_goal.size != self.x_start.size:
            raise ShapeError("x_goal", self.x_start.shape, self.x_goal.shape)
        self.duration = _positive(duration, "duration")
        self.t0 = float(t0)
        self.size = self.x_start.size
        self._delta = self.x_goal - self.x_start

    def __call__(self, t: float) -> TrajectoryPoint:
        T = self.duration
        p, dp, ddp = quintic((t - self.t0) / T)
        d = self._delta
        return self.x_start + p * d, (dp / T) * d, (ddp / (T * T)) * d


class Stacked(Trajectory):
    """Concatenate trajectories, one per feature point (or group of points), in order."""

    def __init__(self, *trajectories: Trajectory | Sequence[Trajectory]):
        if len(trajectories) == 1 and isinstance(trajectories[0], list | tuple):
            trajectories = tuple(trajectories[0])
        if not trajectories:
            raise InputError("Stacked needs at least one trajectory")
        for i, tr in enumerate(trajectories):
            if not callable(tr) or not hasattr(tr, "size"):
                raise InputError(
                    f"Stacked: item {i} is not a trajectory (wrap it with from_callable)")
        self.parts = tuple(trajectories)
        self.size = int(sum(tr.size for tr in self.parts))
        self._slices = []
        start = 0
        for tr in self.parts:
            self._slices.append(slice(start, start + tr.size))
            start += tr.size

    def __call__(self, t: float) -> TrajectoryPoint:
        x = np.empty(self.size)
        dx = np.empty(self.size)
        ddx = np.empty(self.size)
        for sl, tr in zip(self._slices, self.parts, strict=True):
            x[sl], dx[sl], ddx[sl] = tr(t)
        return x, dx, ddx


class Blend(Trajectory):
    """Move from a start image point, at rest, into ``target`` over ``duration`` [s].

    .. math::  x_d(t) = x_s + p(s)\\,(x_T(t) - x_s),\\quad s = (t - t_0)/T

    with the quintic ``p`` of :func:`quintic`. So ``x_d(t_0) = x_s`` with zero velocity and
    acceleration, and from ``t_0 + T`` on, ``x_d`` equals ``target`` with its velocity and
    acceleration (C^2 at both ends). Derivatives are exact:
    ``dx_d = p dx_T + p' (x_T - x_s)/T``, ``ddx_d = p ddx_T + 2 p' dx_T / T + p'' (x_T - x_s)/T^2``.

    Args:
        x_start: start image point(s) ``(2N,)`` [px], e.g. the measured x(0).
        target: the trajectory to merge into (same size).
        duration: blend time T [s].
        t0: blend start time [s] (``x_start`` is held before it).
    """

    def __init__(self, x_start, target: Trajectory, duration: float, t0: float = 0.0):
        self.x_start = _points(x_start, "x_start").ravel()
        if getattr(target, "size", None) != self.x_start.size:
            raise ShapeError("target trajectory", (self.x_start.size,),
                             (getattr(target, "size", -1),))
        self.target, self.duration = target, _positive(duration, "duration")
        self.t0, self.size = float(t0), self.x_start.size
        self._fixed = type(target) is Constant

    def __call__(self, t: float) -> TrajectoryPoint:
        T = self.duration
        s = (t - self.t0) / T
        if self._fixed and s < 1.0:
            return self._into_fixed(*quintic(s))
        xt, dxt, ddxt = self.target(t)
        if s >= 1.0:
            return xt, dxt, ddxt
        p, dp, ddp = quintic(s)
        e = xt - self.x_start  # (in place below: the same sums in the same order, fewer arrays)
        x = e * p
        x += self.x_start
        dx = dxt * p
        dx += e * (dp / T)
        ddx = ddxt * p
        ddx += dxt * (2.0 * dp / T)
        ddx += e * (ddp / (T * T))
        return x, dx, ddx

    def _into_fixed(self, p: float, dp: float, ddp: float) -> TrajectoryPoint:
        """The blend into a :class:`Constant`: the general sums without their zero terms
        (``0 p``, ``0 (2 p' / T)``: ``+0`` as ``p, p' >= 0``; the ``+ 0.0`` left maps ``-0``
        to ``+0`` as they do): the same bits, three arrays fewer."""
        T, e = self.duration, self.target.x - self.x_start
        x = e * p
        x += self.x_start
        dx, ddx = e * (dp / T), e * (ddp / (T * T))
        dx += 0.0
        ddx += 0.0
        return x, dx, ddx


class CallableTrajectory(Trajectory):
    """A user function wrapped as a trajectory; see :func:`from_callable`."""

    def __init__(self, f: Callable, size: int, returns_derivatives: bool, fd_step: float):
        self.f = f
        self.size = int(size)
        self.returns_derivatives = returns_derivatives
        self.fd_step = float(fd_step)

    def _check(self, value, name: str, t: float) -> np.ndarray:
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 2:
            arr = arr.ravel()
        if arr.shape != (self.size,):
            raise ShapeError(name, (self.size,), np.shape(value))
        if not np.all(np.isfinite(arr)):
            raise InputError(f"'{name}' is not finite at t = {t:.6g} s: {arr}")
        return arr

    def _position(self, t: float) -> np.ndarray:
        return self._check(self.f(t), "x_d", t)

    def __call__(self, t: float) -> TrajectoryPoint:
        t = float(t)
        if self.returns_derivatives:
            out = self.f(t)
            return (self._check(out[0], "x_d", t), self._check(out[1], "dx_d", t),
                    self._check(out[2], "ddx_d", t))
        h = self.fd_step
        xm, x0, xp = self._position(t - h), self._position(t), self._position(t + h)
        return x0, (xp - xm) / (2.0 * h), (xp - 2.0 * x0 + xm) / (h * h)


def from_callable(f: Callable, fd_step: float = 1e-4) -> CallableTrajectory:
    """Wrap a user function as a trajectory.

    ``f(t)`` returns either the tuple ``(x_d, dx_d, ddx_d)`` (exact derivatives, preferred) or
    only ``x_d``; then the derivatives are central finite differences with step ``fd_step`` [s]
    (second order accurate; the acceleration loses about half the digits). Arrays may be
    ``(2N,)`` or ``(N, 2)``. Shapes and finiteness are checked now (at t = 0) and at every call.

    Raises:
        ShapeError, NonFiniteInput, InputError: ``f(0)`` has a bad shape or is not finite.
    """
    if not callable(f):
        raise InputError("from_callable needs a callable f(t)")
    out = f(0.0)
    returns_derivatives = isinstance(out, tuple | list) and len(out) == 3 and np.ndim(out[0]) >= 1
    first = np.asarray(out[0] if returns_derivatives else out, dtype=float)
    x0 = _points(first, "x_d")
    traj = CallableTrajectory(f, x0.size, returns_derivatives, _positive(fd_step, "fd_step"))
    traj(0.0)  # full validation of the first sample
    return traj


def check_in_image(traj: Trajectory, camera, duration: float, dt: float | None = None,
                   margin: float = 0.0) -> None:
    """Check that ``traj`` stays inside the camera image on ``[0, duration]``.

    Samples every ``dt`` [s] (default ``duration / 2000``, at most 10 ms) plus the end time.
    A camera without ``width``/``height`` has an unbounded image: nothing to check.

    Raises:
        TrajectoryOutsideImage: at the first sample whose point(s) leave the image
            (shrunk by ``margin`` [px]).
    """
    if camera.width is None or camera.height is None:
        return
    duration = _positive(duration, "duration")
    if dt is None:
        dt = min(duration / 2000.0, 0.01)
    dt = _positive(dt, "dt")
    n = int(np.ceil(duration / dt))
    times = np.append(np.arange(n) * dt, duration)
    for t in times:
        x = traj(float(t))[0]
        if not np.all(camera.in_image(x.reshape(-1, 2), margin=margin)):
            raise TrajectoryOutsideImage(float(t), x, camera.width, camera.height)
