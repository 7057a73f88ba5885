"""Closed-loop simulation of a controller on the true arm and camera.

Two ways to run the paper's "sampling period 5 ms" (paper_3dof_model.md section 7):

* ``mode="sampled"``: a digital controller. Every control period the camera is read, the
  controller steps once, its command is held (zero-order hold) and its estimates are updated
  by forward Euler, ``a_hat += period * rates``. The plant is integrated by RK4 at
  ``integrator_step`` in between.
* ``mode="continuous"``: the continuous-time closed loop. The controller is evaluated at every
  RK4 stage and its estimates are integrated together with the plant state
  ``[q, dq, a_hat]``; ``control_period`` is then only the recording period.

A run that leaves its bounds (non-finite state, joint speed or image error above a bound, a
feature point at or behind the camera, a runtime fault in the controller) stops with status
``"aborted: <reason>"`` and returns everything recorded until then; it never raises for these.
Inside the loop numpy floating-point warnings are silenced (``np.errstate``): the guard
checks the state and the controller output for non-finite values instead.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
import pinocchio as pin

from ..errors import InputError, InvalidTiming, RuntimeFault, ShapeError, as_vector
from .integrators import is_vector_space, rk4_held_torque, rk4_step
from .plant import TorquePlant, VelocityPlant, make_plant
from .result import SimulationResult
from .sensors import CameraSensor, FeatureMeasurement, SensorModel

__all__ = ["simulate", "check_timing"]

MODES = ("sampled", "continuous")


class _Abort(Exception):
    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def check_timing(duration: float, control_period: float, integrator_step: float) -> tuple[int, int]:
    """Validate the timing; return (number of control periods, integrator steps per period).

    Raises:
        InvalidTiming: non-positive values, ``control_period`` not an integer multiple of
            ``integrator_step``, or a duration shorter than one control period.
    """
    for name, value in (("duration", duration), ("control_period", control_period),
                        ("integrator_step", integrator_step)):
        v = float(value)
        if not (np.isfinite(v) and v > 0):
            raise InvalidTiming(f"{name} must be a positive finite number of seconds, "
                                f"got {value!r}")
    ratio = control_period / integrator_step
    steps = int(round(ratio))
    if steps < 1 or abs(ratio - steps) > 1e-9 * max(1.0, ratio):
        raise InvalidTiming(
            f"control_period {control_period} s must be an integer multiple of integrator_step "
            f"{integrator_step} s (ratio {ratio:.6g})"
        )
    n_periods = int(np.floor(duration / control_period + 1e-9))
    if n_periods < 1:
        raise InvalidTiming(f"duration {duration} s is shorter than one control period "
                            f"{control_period} s")
    return n_periods, steps


class _Progress:
    """A minimal progress bar on stderr, refreshed at most every 0.25 s."""

    def __init__(self, total: float, enabled: bool, width: int = 30):
        self.total = total
        self.enabled = enabled
        self.width = width
        self.start = time.perf_counter()
        self.last = -1.0

    def update(self, t: float, force: bool = False) -> None:
        now = time.perf_counter()
        if not force and now - self.last < 0.25:
            return
        self.last = now
        frac = min(max(t / self.total, 0.0), 1.0)
        fill = int(round(frac * self.width))
        bar = "#" * fill + "." * (self.width - fill)
        sys.stderr.write(f"\rsimulate [{bar}] {100 * frac:5.1f}%  t = {t:.2f}/{self.total:.2f} s"
                         f"  ({now - self.start:.1f} s)")
        sys.stderr.flush()

    def close(self, t: float) -> None:
        self.update(t, force=True)
        sys.stderr.write("\n")
        sys.stderr.flush()


def _joint_limit_index(model: pin.Model):
    """q indices and bounds of the 1-to-1 (nq == nv) joints with finite position limits."""
    idx = []
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nq == jm.nv:
            idx.extend(range(jm.idx_q, jm.idx_q + jm.nq))
    idx = np.asarray(idx, dtype=int)
    lo = np.asarray(model.lowerPositionLimit, dtype=float)[idx]
    hi = np.asarray(model.upperPositionLimit, dtype=float)[idx]
    keep = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
    return idx[keep], lo[keep], hi[keep]


def simulate(
    robot,
    camera,
    controller,
    trajectory,
    q0,
    dq0=None,
    duration: float = 30.0,
    control_period: float = 0.005,
    integrator_step: float = 0.001,
    mode: str = "sampled",
    sensors: SensorModel | None = None,
    torque_limits=None,
    servo_time_constant: float = 0.0,
    progress: bool = False,
    max_joint_speed: float = 50.0,
    max_error_px: float = 1.0e4,
    min_depth: float = 0.0,
) -> SimulationResult:
    """Run ``controller`` on the true ``robot`` seen by the true ``camera``.

    Args:
        robot: the TRUE arm (:class:`~visadapt.robot.RobotModel`); its inertias drive the plant.
        camera: the TRUE camera (:class:`~visadapt.camera.PinholeCamera`).
        controller: object with ``command_kind`` ("torque" / "velocity"), ``name``,
            ``estimates``, ``set_estimates(v)``, ``split_estimates(v)`` and
            ``step(t, q, dq, x, dx, x_d, dx_d, ddx_d) -> StepResult``.
        trajectory: ``trajectory(t) -> (x_d, dx_d, ddx_d)``, each (2N,) [px, px/s, px/s^2].
        q0: initial configuration (nq,) (or one angle per DOF (nv,) if nq != nv) [rad].
        dq0: initial joint velocity (nv,) [rad/s] (default 0).
        duration: simulated time [s] (rounded down to whole control periods).
        control_period: controller period [s] (sampled) / recording period (continuous).
        integrator_step: RK4 step [s]; ``control_period`` must be an integer multiple of it.
        mode: "sampled" (ZOH + forward-Euler estimates) or "continuous" (see module doc).
        sensors: camera realism (:class:`SensorModel`); ``None``: ideal. Sampled mode only.
        torque_limits: ``None``: ``model.effortLimit`` where finite; ``False``: none; or a
            scalar / per-joint array [N m]. Commands beyond them are clipped and counted.
        servo_time_constant: velocity servo lag T [s] for the kinematic scheme (0: ideal).
            With the ideal servo, ``dq`` passed to the controller (and recorded) is the
            joint velocity just before the instant: the previous held command (sampled), or
            the command of the previous RK4 stage (continuous; this breaks the algebraic
            loop ``dq = command(dq)``, exact for laws whose command does not use ``dq``).
        progress: print a progress bar on stderr.
        max_joint_speed: abort when ``max |dq|`` exceeds it [rad/s].
        max_error_px: abort when ``|x - x_d|`` exceeds it [px].
        min_depth: abort when a feature depth is at or below it [m].

    Returns:
        :class:`SimulationResult` with one row per control instant ``0, T, ..., K T``.

    Raises:
        InvalidTiming, ShapeError, NonFiniteInput, InputError: bad arguments (never for a
            run that diverges: that returns with status "aborted: ...").
    """
    if mode not in MODES:
        raise InputError(f"mode must be one of {MODES}, got {mode!r}")
    n_periods, substeps = check_timing(duration, control_period, integrator_step)
    Tc = float(control_period)
    h = float(integrator_step)
    model = robot.model
    nq, nv = model.nq, model.nv
    q0 = np.asarray(q0, dtype=float)
    if nq != nv and q0.shape == (nv,):
        q0 = robot.configuration(q0)
    q0 = as_vector(q0, "q0", nq).copy()
    dq0 = np.zeros(nv) if dq0 is None else as_vector(dq0, "dq0", nv).copy()
    n_pts = robot.n_features
    size = 2 * n_pts
    x_d0 = np.asarray(trajectory(0.0)[0], dtype=float)
    if x_d0.shape != (size,):
        raise ShapeError("trajectory x_d", (size,), x_d0.shape)
    kind = getattr(controller, "command_kind", None)
    plant = make_plant(robot, kind, torque_limits, servo_time_constant)
    if isinstance(plant, VelocityPlant) and not plant.ideal and h > plant.time_constant:
        raise InvalidTiming(f"integrator_step {h} s must not exceed the servo time constant "
                            f"{plant.time_constant} s (use a step of T/5 or smaller)")
    sensor_model = sensors if sensors is not None else SensorModel()
    if not isinstance(sensor_model, SensorModel):
        raise InputError("sensors must be a SensorModel or None")
    if mode == "continuous" and not sensor_model.ideal:
        raise InputError("sensor realism (noise, quantisation, frame rate, latency, "
                         "difference velocity) needs mode='sampled'")
    sensor = CameraSensor(sensor_model, Tc)
    measure = FeatureMeasurement(robot, camera)
    for nm, bound in (("max_joint_speed", max_joint_speed), ("max_error_px", max_error_px)):
        if not float(bound) > 0:
            raise InputError(f"{nm} must be > 0, got {bound!r}")

    est0 = np.array(controller.estimates, dtype=float).ravel()
    n_est = est0.size
    controller.set_estimates(est0.copy())

    # -- preallocated records ------------------------------------------------------------------
    R = n_periods + 1
    nan = np.nan
    T_ = np.arange(R) * Tc
    Q = np.full((R, nq), nan)
    V = np.full((R, nv), nan)
    TAU = np.full((R, nv), nan)
    TAU_A = np.full((R, nv), nan)
    DQC = np.full((R, nv), nan)
    X = np.full((R, size), nan)
    DX = np.full((R, size), nan)
    XM = np.full((R, size), nan)
    DXM = np.full((R, size), nan)
    XD = np.full((R, size), nan)
    DXD = np.full((R, size), nan)
    Z = np.full((R, n_pts), nan)
    ZH = np.full((R, n_pts), nan)
    EST = np.full((R, n_est), nan)
    SIG = np.full(R, nan)
    S = np.full((R, nv), nan)
    DAMP = np.zeros(R, dtype=bool)
    torque = isinstance(plant, TorquePlant)
    ideal_servo = isinstance(plant, VelocityPlant) and plant.ideal
    cmd_rec = TAU if torque else DQC

    max_speed = float(max_joint_speed)
    max_err2 = float(max_error_px) ** 2
    zmin = float(min_depth)
    isfinite = np.isfinite
    # visadapt controllers offer unchecked entry points: the loop guarantees their inputs
    # (float arrays of the right shapes; q, dq and the estimates checked by check_state, x
    # finite since check_depth runs first); other controllers get the public methods
    step = getattr(controller, "_step_trusted", None) or controller.step
    set_est = getattr(controller, "_set_estimates_trusted", None) or controller.set_estimates
    float64 = np.dtype(float)
    ndarray = np.ndarray

    def traj(t):
        xd, dxd, ddxd = trajectory(t)
        if not (type(xd) is ndarray and type(dxd) is ndarray and type(ddxd) is ndarray
                and xd.dtype == float64 and dxd.dtype == float64 and ddxd.dtype == float64
                and xd.shape == dxd.shape == ddxd.shape == (size,)):  # fmt: skip
            xd, dxd, ddxd = (np.asarray(a, dtype=float) for a in (xd, dxd, ddxd))
            for nm, a in (("trajectory x_d", xd), ("trajectory dx_d", dxd),
                          ("trajectory ddx_d", ddxd)):  # fmt: skip
                if a.shape != (size,):
                    raise ShapeError(nm, (size,), a.shape)
        return xd, dxd, ddxd
    bar = _Progress(n_periods * Tc, bool(progress))
    status = "ok"
    last = -1
    t = 0.0
    clock = [0.0]  # time of the latest controller evaluation [s]
    wall0 = time.perf_counter()

    def check_depth(z):
        if min(z.tolist()) <= zmin:
            i = int(np.argmin(z))
            raise _Abort(f"feature point {i} at or behind the camera (depth {z[i]:.4g} m)")

    def call_controller(t, q, v, xm, dxm, xd, dxd, ddxd):
        try:
            return step(t, q, v, xm, dxm, xd, dxd, ddxd)
        except (RuntimeFault, np.linalg.LinAlgError) as exc:
            raise _Abort(f"controller {type(exc).__name__}: {exc}") from None

    max_speed2 = max_speed * max_speed

    def check_state(q, v, est):
        # common case in three dot products: a finite sum means finite entries, and
        # max |v| <= |v|; the exact tests run only when these do not settle it
        vv = v @ v
        if not math.isfinite(q @ q + vv + est @ est) and not (
                isfinite(q).all() and isfinite(v).all() and isfinite(est).all()):
            raise _Abort("non-finite state")
        if not vv <= max_speed2:
            speed = np.abs(v).max(initial=0.0)
            if speed > max_speed:
                raise _Abort(f"joint speed {speed:.4g} rad/s above max_joint_speed "
                             f"{max_speed:g}")

    def record_output(k, res, x, xd):
        cmd = np.asarray(res.command, dtype=float)
        rates = np.asarray(res.rates, dtype=float)
        if cmd.shape != (nv,):
            raise ShapeError("controller command", (nv,), cmd.shape)
        if rates.shape != (n_est,):
            raise ShapeError("controller rates", (n_est,), rates.shape)
        cmd_rec[k] = cmd
        ZH[k] = res.z_hat
        SIG[k] = res.sigma_min
        S[k] = res.s
        DAMP[k] = res.damped
        if not math.isfinite(cmd @ cmd + rates @ rates) and not (
                isfinite(cmd).all() and isfinite(rates).all()):
            raise _Abort("non-finite controller output")
        e = x - xd
        if e @ e > max_err2:
            raise _Abort(f"image error {np.sqrt(e @ e):.4g} px above max_error_px "
                         f"{max_err2 ** 0.5:g}")
        return cmd, rates

    q = q0
    v = dq0
    est = est0.copy()
    with np.errstate(all="ignore"):
        try:
            if mode == "sampled":
                data = plant.data if torque else None
                vector_space = is_vector_space(model)
                for k in range(R):
                    t = k * Tc
                    last = k
                    Q[k] = q
                    V[k] = v
                    EST[k] = est
                    check_state(q, v, est)
                    x, dx, z = measure(q, v)
                    X[k] = x
                    DX[k] = dx
                    Z[k] = z
                    xd, dxd, ddxd = traj(t)
                    XD[k] = xd
                    DXD[k] = dxd
                    check_depth(z)
                    xm, dxm = sensor(k, x, dx)
                    XM[k] = xm
                    DXM[k] = dxm
                    res = call_controller(t, q, v, xm, dxm, xd, dxd, ddxd)
                    cmd, rates = record_output(k, res, x, xd)
                    if torque:
                        tau_a = plant.saturate(cmd)
                        TAU_A[k] = tau_a
                    if k == n_periods:
                        break
                    est = est + Tc * rates
                    set_est(est)
                    if torque:
                        q, v = rk4_held_torque(model, data, q, v, tau_a, h, substeps,
                                               vector_space)
                    elif ideal_servo:
                        q = pin.integrate(model, q, Tc * cmd)
                        v = cmd.copy()
                    else:
                        T_lag = plant.time_constant

                        def lag(_t, _q, y, cmd=cmd, T_lag=T_lag):
                            return y, (cmd - y) / T_lag

                        for i in range(substeps):
                            q, v = rk4_step(model, lag, t + i * h, q, v, h)
                    if progress:
                        bar.update(t)
            else:
                has_v = not ideal_servo
                off = nv if has_v else 0
                holder = {"cmd": dq0.copy(), "out": None}
                aba = pin.aba
                pdata = plant.data if torque else None
                T_lag = getattr(plant, "time_constant", 0.0)

                def f(t, q, y):
                    clock[0] = t
                    e = y[off:]
                    set_est(e)
                    vm = y[:nv] if has_v else holder["cmd"]
                    x, dx, z = measure(q, vm)
                    check_depth(z)
                    xd, dxd, ddxd = traj(t)
                    res = call_controller(t, q, vm, x, dx, xd, dxd, ddxd)
                    cmd = np.asarray(res.command, dtype=float)
                    rates = np.asarray(res.rates, dtype=float)
                    holder["out"] = (vm, x, dx, z, xd, dxd, res)
                    if torque:
                        tau_a = plant.saturate(cmd)
                        return vm, np.concatenate((aba(model, pdata, q, vm, tau_a), rates))
                    if has_v:
                        return vm, np.concatenate(((cmd - vm) / T_lag, rates))
                    holder["cmd"] = cmd
                    return cmd, rates

                y = np.concatenate((dq0, est0)) if has_v else est0.copy()
                for k in range(R):
                    t = k * Tc
                    last = k
                    Q[k] = q
                    vk = y[:nv] if has_v else holder["cmd"]
                    V[k] = vk
                    EST[k] = y[off:]
                    check_state(q, vk, y[off:])
                    k1 = f(t, q, y)
                    vm, x, dx, z, xd, dxd, res = holder["out"]
                    X[k] = x
                    DX[k] = dx
                    XM[k] = x
                    DXM[k] = dx
                    Z[k] = z
                    XD[k] = xd
                    DXD[k] = dxd
                    cmd, _ = record_output(k, res, x, xd)
                    if torque:
                        TAU_A[k] = plant.saturate(cmd)
                    if k == n_periods:
                        break
                    tk = t
                    q, y = rk4_step(model, f, tk, q, y, h, k1=k1)
                    for i in range(1, substeps):
                        q, y = rk4_step(model, f, tk + i * h, q, y, h)
                    if progress:
                        bar.update(t)
                est = y[off:].copy()
                set_est(est)
        except _Abort as ab:
            status = f"aborted: {ab.reason} at t = {max(t, clock[0]):.4f} s"
            if last >= 0 and np.isfinite(EST[last]).all():
                set_est(EST[last].copy())  # the controller keeps the last recorded estimates
    wall = time.perf_counter() - wall0
    if progress:
        bar.close(t)

    n = last + 1
    T_ = T_[:n]
    rows = slice(0, n)
    Q, V, TAU, TAU_A, DQC = Q[rows], V[rows], TAU[rows], TAU_A[rows], DQC[rows]
    X, DX, XM, DXM, XD, DXD = X[rows], DX[rows], XM[rows], DXM[rows], XD[rows], DXD[rows]
    Z, ZH, EST, SIG, S, DAMP = Z[rows], ZH[rows], EST[rows], SIG[rows], S[rows], DAMP[rows]

    ex = controller.split_estimates(est0)
    sizes = [0 if p is None else np.asarray(p).size for p in ex]
    columns = getattr(controller, "estimate_slices", None)
    columns = columns() if callable(columns) else None
    parts = [] if (columns is not None or not n) else [controller.split_estimates(e) for e in EST]

    def stack(i):
        if sizes[i] == 0:
            return np.zeros((n, 0))
        if columns is not None:  # the split is a fixed set of columns: one slice
            return np.array(EST[:, columns[i]], dtype=float).reshape(n, -1)
        return np.array([np.asarray(p[i], dtype=float).ravel() for p in parts]).reshape(n, -1)

    a_d, a_z, a_zp = stack(0), stack(1), stack(2)
    saturated = (np.abs(TAU) > plant.limits) if torque else np.zeros((n, nv), dtype=bool)
    if camera.width is not None and camera.height is not None:
        pts = X.reshape(n, n_pts, 2)
        with np.errstate(invalid="ignore"):
            inside = ((pts[..., 0] >= 0) & (pts[..., 0] <= camera.width)
                      & (pts[..., 1] >= 0) & (pts[..., 1] <= camera.height))
        outside = ~inside & np.isfinite(pts).all(axis=-1)
    else:
        outside = np.zeros((n, n_pts), dtype=bool)
    jidx, jlo, jhi = _joint_limit_index(model)
    if jidx.size:
        qq = Q[:, jidx]
        jl = np.any((qq < jlo) | (qq > jhi), axis=1)
    else:
        jl = np.zeros(n, dtype=bool)

    metadata = {
        "controller": getattr(controller, "name", type(controller).__name__),
        "robot": getattr(robot, "name", "robot"),
        "command_kind": kind,
        "mode": mode,
        "duration_s": n_periods * Tc,
        "control_period_s": Tc,
        "integrator_step_s": h,
        "wall_time_s": wall,
        "n_features": n_pts,
        "nq": nq,
        "nv": nv,
        "joint_names": list(getattr(robot, "joint_names", ())),
        "plant": plant.describe(),
        "sensors": sensor_model.to_dict(),
        "max_joint_speed": max_speed,
        "max_error_px": float(max_error_px),
        "min_depth": zmin,
        "q0": q0.tolist(),
        "dq0": dq0.tolist(),
        "trajectory": type(trajectory).__name__,
        "estimate_sizes": sizes,
    }
    return SimulationResult(
        t=T_, q=Q, dq=V, tau=TAU, tau_applied=TAU_A, dq_cmd=DQC,
        x=X, dx=DX, x_meas=XM, dx_meas=DXM, x_d=XD, dx_d=DXD,
        z=Z, z_hat=ZH, estimates=EST, a_d_hat=a_d, a_z_hat=a_z, a_zperp_hat=a_zp,
        sigma_min=SIG, s=S, damped=DAMP, saturated=saturated, outside_image=outside,
        joint_limit_violation=jl, status=status, metadata=metadata,
    )
