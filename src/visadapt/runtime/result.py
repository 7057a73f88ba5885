"""What a simulation returns, and how it is written to and read from disk.

A run folder holds ``result.npz`` (the recorded arrays, one row per control instant) and
``summary.json`` (the keys of the output contract, architecture.md section 7, plus a few
extras). Both are written atomically and carry the same ``run_id`` (file format and encodings:
:mod:`visadapt.runtime.storage`). :func:`load` reads a folder back, with a typed
:class:`~visadapt.errors.ResultFileDamaged` for a damaged file.

The summary's ``status`` (:meth:`SimulationResult.outcome`) is one of:

* ``ok``: ran to the end, converged, nothing flagged;
* ``degraded: <what>``: ran to the end, but with torque saturation, joint-limit violations,
  features outside the image, pseudo-inverse damping near rank loss (``rank_loss_steps``:
  not the condition-number bound's deliberate damping) on more than
  :data:`DEGRADED_DAMPED_FRACTION` of the steps, or (runs of at least
  :data:`CONVERGENCE_MIN_DURATION_S`) an RMS error per feature point over the last 5 s
  above max(1 px, 3 x the pixel noise) (:mod:`visadapt.runtime.convergence`);
* ``aborted: <reason>``: the loop left its bounds (data kept up to then);
* ``interrupted: <signal> at t = ...``: stopped by SIGINT / SIGTERM (data kept up to then).

It is judged on the errors of ``x``: the true image in a simulation (the measured frames,
noise included, are ``x_meas``), the measured image in a servo loop's log without a truth
(``judged_on`` says which). :attr:`visadapt.servo.ServoLoop.status` is this same status.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, fields

import numpy as np

from ..errors import InputError, OutputError, RobotFileNotFound
from .convergence import converged, convergence_limit_px, per_point_rms
from .storage import atomic_write, encode, new_run_id, npz_bytes, read_npz

__all__ = ["SimulationResult", "load", "SUMMARY_KEYS", "EXTRA_SUMMARY_KEYS", "ERROR_TIMES_S"]

#: The keys of summary.json fixed by the output contract (architecture.md section 7).
SUMMARY_KEYS = (
    "controller",
    "robot",
    "duration_s",
    "control_period_s",
    "integrator_step_s",
    "initial_error_px",
    "final_error_px",
    "rms_error_last_5s_px",
    "max_error_px",
    "error_px_at",
    "max_abs_torque",
    "true_depth_range_m",
    "estimated_depth_range_m",
    "estimated_depth_crossed_zero",
    "min_sigma_Jstar_hat",
    "wall_time_s",
    "status",
)
#: Extra keys written by the simulator.
EXTRA_SUMMARY_KEYS = (
    "torque_saturation_events",
    "joint_limit_violations",
    "features_outside_image",
    "timing_mode",
    "law_mode",
    "damped_steps",
    "rank_loss_steps",
    "task_initial_error_px",
    "dropped_frames",
    "measurement_missing_steps",
    "peak_command_over_limit",
    "refused_command_over_limit",
    "judged_on",
    "out_of_order_frames",
    "rms_per_point_last_5s_px",
    "run_id",
)
#: ``judged_on``: the errors are of the true image (a simulation: the plant's true
#: projection) or, without a truth (a servo loop on a real arm), of the measured image.
TRUE_IMAGE, MEASURED_IMAGE = "true image", "measured image"
#: Times [s] reported in ``error_px_at`` (only those within the run).
ERROR_TIMES_S = (1, 5, 10, 30)

#: Damped steps above this fraction of the run make it "degraded".
DEGRADED_DAMPED_FRACTION = 0.1
#: Runs shorter than this [s] are not judged on convergence (the last 5 s hold the transient).
CONVERGENCE_MIN_DURATION_S = 10.0

RESULT_FILE = "result.npz"
SUMMARY_FILE = "summary.json"


def _num(value):
    """A JSON-safe float (None for NaN/inf, and for None: a non-finite value saved before)."""
    if value is None:
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def _nanreduce(fn, arr):
    arr = np.asarray(arr, dtype=float)
    if arr.size == 0 or not np.any(np.isfinite(arr)):
        return float("nan")
    return float(fn(arr[np.isfinite(arr)]))


@dataclass(eq=False)
class SimulationResult:
    """Recorded closed-loop run: one row per control instant ``t_k = k * control_period``.

    Attributes:
        t: time (T,) [s].
        q: configuration (T, nq); dq: joint velocity passed to the controller (T, nv) [rad/s].
        tau: commanded torque (T, nv) [N m] (NaN for the kinematic scheme).
        tau_applied: torque applied after saturation (T, nv) [N m] (NaN for kinematic).
        dq_cmd: joint velocity command (T, nv) [rad/s] (NaN for torque control).
        x, dx: TRUE image points / velocities (T, 2N) [px, px/s].
        x_meas, dx_meas: what the controller received (equal to x, dx with ideal sensors).
        x_d, dx_d: desired image trajectory (T, 2N) [px, px/s]: the reference the law
            tracks (in robust mode blended in from x(0), :class:`visadapt.runtime.trajectories.Blend`).
        x_d_task: the task's desired image trajectory (T, 2N) [px], before any blend (what
            the user asked for; equal to ``x_d`` in paper mode; ``x_d`` when not given, and in
            files written before it was stored).
        z: true depths (T, N) [m]; z_hat: the controller's estimated depths (T, N) [m].
        estimates: all estimates (T, n_est) at t_k; a_d_hat, a_z_hat, a_zperp_hat: split.
        sigma_min: smallest singular value of J*^ (T,) [px m/rad].
        s: sliding vector (T, nv); damped: pseudo-inverse damping active (T,).
        saturated: commanded torque beyond its limit, per joint (T, nv).
        outside_image: true feature point outside the image rectangle (T, N).
        joint_limit_violation: a joint outside the model's position limits (T,).
        status: "ok", "aborted: <reason>" or "interrupted: <signal> at t = ... s" (the
            summary refines "ok" into "ok" / "degraded: ...", see :meth:`outcome`).
        metadata: run settings (controller, robot, mode, timings, plant, sensors, wall time).
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    tau_applied: np.ndarray
    dq_cmd: np.ndarray
    x: np.ndarray
    dx: np.ndarray
    x_meas: np.ndarray
    dx_meas: np.ndarray
    x_d: np.ndarray
    dx_d: np.ndarray
    z: np.ndarray
    z_hat: np.ndarray
    estimates: np.ndarray
    a_d_hat: np.ndarray
    a_z_hat: np.ndarray
    a_zperp_hat: np.ndarray
    sigma_min: np.ndarray
    s: np.ndarray
    damped: np.ndarray
    saturated: np.ndarray
    outside_image: np.ndarray
    joint_limit_violation: np.ndarray
    x_d_task: np.ndarray | None = None
    status: str = "ok"
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.x_d_task is None:
            self.x_d_task = self.x_d

    # -- derived quantities ---------------------------------------------------------------------
    @property
    def ok(self) -> bool:
        """True when the run finished (status "ok"), False when it was aborted."""
        return self.status == "ok"

    @property
    def error(self) -> np.ndarray:
        """Image error x - x_d (T, 2N) [px] of the true image points."""
        return self.x - self.x_d

    @property
    def error_norm(self) -> np.ndarray:
        """Norm of the stacked image error (T,) [px]."""
        return np.linalg.norm(self.error, axis=1)

    @property
    def n_points(self) -> int:
        """Number of feature points N (the image arrays hold 2N columns; at least 1)."""
        return max(int(self.x.shape[1]) // 2, 1) if self.x.ndim == 2 else 1

    @property
    def control_period(self) -> float:
        """Control period [s] (the spacing of ``t``)."""
        return float(self.metadata["control_period_s"])

    @property
    def record_period(self) -> float:
        """Time between rows [s]: the control period, times ``decimate`` of a decimated save."""
        return self.control_period * int(self.metadata.get("decimate", 1))

    def at(self, time_s: float) -> int | None:
        """Row index of the control instant nearest ``time_s`` [s] (None outside the run)."""
        if self.t.size == 0:
            return None
        k = int(round(float(time_s) / self.record_period))
        if k < 0 or k >= self.t.size:
            return None
        return k

    def summary(self) -> dict:
        """The summary.json dictionary (contract keys, then the extras)."""
        en = self.error_norm
        meta = self.metadata
        t = self.t
        n = t.size
        if n:
            t_end = float(t[-1])
            last5 = en[t >= t_end - 5.0 - 1e-9]
            rms5 = _nanreduce(lambda a: np.sqrt(np.mean(a * a)), last5)
        else:
            rms5 = float("nan")
        at = {}
        for T in ERROR_TIMES_S:
            k = self.at(T)
            if k is not None and abs(t[k] - T) <= 0.5 * self.record_period + 1e-12:
                at[str(T)] = _num(en[k])
        kinematic = meta.get("command_kind") == "velocity"
        if kinematic:
            max_tau = None
        else:
            max_tau = [_num(_nanreduce(np.max, np.abs(col))) for col in self.tau.T]
        z_hat_finite = self.z_hat[np.isfinite(self.z_hat)]
        out = {
            "controller": meta.get("controller"),
            "robot": meta.get("robot"),
            "duration_s": _num(meta.get("duration_s", float("nan"))),
            "control_period_s": _num(meta.get("control_period_s", float("nan"))),
            "integrator_step_s": _num(meta.get("integrator_step_s", float("nan"))),
            "initial_error_px": _num(en[0]) if n else None,
            "final_error_px": _num(en[np.isfinite(en)][-1]) if np.any(np.isfinite(en)) else None,
            "rms_error_last_5s_px": _num(rms5),
            "max_error_px": _num(_nanreduce(np.max, en)),
            "error_px_at": at,
            "max_abs_torque": max_tau,
            "true_depth_range_m": [_num(_nanreduce(np.min, self.z)),
                                   _num(_nanreduce(np.max, self.z))],
            "estimated_depth_range_m": [_num(_nanreduce(np.min, self.z_hat)),
                                        _num(_nanreduce(np.max, self.z_hat))],
            "estimated_depth_crossed_zero": bool(np.any(z_hat_finite <= 0.0)),
            "min_sigma_Jstar_hat": _num(_nanreduce(np.min, self.sigma_min)),
            "wall_time_s": _num(meta.get("wall_time_s", float("nan"))),
            "status": None,
            "torque_saturation_events": int(np.count_nonzero(np.any(self.saturated, axis=1))),
            "joint_limit_violations": int(np.count_nonzero(self.joint_limit_violation)),
            "features_outside_image": int(np.count_nonzero(np.any(self.outside_image, axis=1))),
            "timing_mode": meta.get("mode"),  # "sampled" | "continuous" (metadata "mode")
            "law_mode": meta.get("law_mode"),
            "damped_steps": int(np.count_nonzero(self.damped)),
            "rank_loss_steps": self._rank_loss_steps(),
            "task_initial_error_px": _num(meta.get("task_initial_error_px", float("nan"))),
            "dropped_frames": int((meta.get("sensor_events") or {}).get("dropped_frames", 0)),
            "measurement_missing_steps": int(
                (meta.get("sensor_events") or {}).get("measurement_missing_steps", 0)),
            "peak_command_over_limit": _num(meta["peak_command_over_limit"])
            if meta.get("peak_command_over_limit") is not None else None,
            "refused_command_over_limit": _num(meta["refused_command_over_limit"])
            if meta.get("refused_command_over_limit") is not None else None,
            "judged_on": self.judged_on,
            "out_of_order_frames": int(meta.get("out_of_order_frames", 0)),
            "rms_per_point_last_5s_px": _num(per_point_rms(rms5, self.n_points)),
        }
        vision = meta.get("vision")
        if vision:  # a rendered camera: its missing frames and the detector against truth
            out.update(lost_frames=int(vision.get("lost", 0)),
                       occluded_frames=int(vision.get("occluded", 0)),
                       detector_corner_error_px=vision.get("corner_error_px"),
                       render_ms_per_frame=vision.get("render_ms"),
                       detect_ms_per_frame=vision.get("detect_ms"))
        out["run_id"] = meta.get("run_id")  # set by save(); the same in result.npz
        out["status"] = self._outcome(out)
        return out

    @property
    def judged_on(self) -> str:
        """What the errors (and the status) are of: ``"true image"`` (``x`` is the truth: a
        simulation, or a servo log given it) or ``"measured image"`` (``x`` is what the
        controller measured, noise included: a servo loop without a truth)."""
        return TRUE_IMAGE if self.metadata.get("truth", True) else MEASURED_IMAGE

    def _rank_loss_steps(self) -> int:
        """Damped steps with sigma_min(J*^) below the controller's rank-loss threshold
        (metadata ``rank_loss_sigma``: robust mode's damping threshold without its
        condition-number bound); every damped step when the run does not record one."""
        sigma = self.metadata.get("rank_loss_sigma")
        if sigma is None:
            return int(np.count_nonzero(self.damped))
        with np.errstate(invalid="ignore"):
            return int(np.count_nonzero(self.damped & (self.sigma_min < float(sigma))))

    def outcome(self) -> str:
        """"ok", "degraded: <what>", "aborted: <reason>" or "interrupted: ..." (module doc)."""
        return self.summary()["status"]

    def _outcome(self, s: dict) -> str:
        if self.status != "ok":
            return self.status
        flags = []
        for key, what in (("torque_saturation_events", "torque-saturation steps"),
                          ("joint_limit_violations", "joint-limit violations"),
                          ("features_outside_image", "steps with features outside the image")):
            if s[key]:
                flags.append(f"{s[key]} {what}")
        n = max(self.t.size, 1)
        if s["rank_loss_steps"] > DEGRADED_DAMPED_FRACTION * n:
            flags.append(f"{s['rank_loss_steps']} damped steps ({100 * s['rank_loss_steps'] / n:.0f} %)")
        noise, rms = (self.metadata.get("sensors") or {}).get("noise_px") or 0.0, s["rms_error_last_5s_px"]
        many = self.n_points > 1
        if (s["duration_s"] or 0.0) >= CONVERGENCE_MIN_DURATION_S and not converged(rms, self.n_points, noise):
            of = (" per point" if many else "") + ("" if s["judged_on"] == TRUE_IMAGE else f" of the {s['judged_on']}")
            pp = s["rms_per_point_last_5s_px"] if many else rms
            flags.append(f"not converged (RMS last 5 s{of} {pp if pp is None else round(pp, 3)}"
                         f" px > {convergence_limit_px(noise):g} px)")
        return "degraded: " + ", ".join(flags) if flags else "ok"

    # -- files ----------------------------------------------------------------------------------
    def arrays(self) -> dict[str, np.ndarray]:
        """The recorded arrays by name (what result.npz holds)."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if f.name not in ("status", "metadata")}

    def save(self, folder: str, *, compact: bool = False, decimate: int = 1) -> str:
        """Write ``result.npz`` and ``summary.json`` into ``folder`` (created); returns it.

        Each file is written atomically (temporary file, then rename) and both carry the same
        ``run_id``. ``compact``: float32, byte-shuffled, duplicates stored once (about 8x
        smaller; :mod:`visadapt.runtime.storage`); default: exact float64 arrays. ``decimate``:
        keep every k-th row in ``result.npz`` (the summary is computed from every row first).

        Raises:
            OutputError: the folder cannot be created or written.
        """
        if isinstance(decimate, bool) or not isinstance(decimate, int | np.integer) or decimate < 1:
            raise InputError(f"decimate must be an integer >= 1, got {decimate!r}")
        try:
            os.makedirs(folder, exist_ok=True)
        except OSError as exc:
            raise OutputError(folder, f"cannot create it ({exc.strerror or exc})") from None
        run_id = new_run_id()
        self.metadata["run_id"] = run_id
        summary = self.summary()
        arrays = self.arrays()
        meta = _jsonable(self.metadata)
        if decimate > 1:
            arrays = {k: v[::decimate] for k, v in arrays.items()}
            meta["decimate"] = int(decimate)
        entries, layout = encode(arrays, compact)
        atomic_write(os.path.join(folder, RESULT_FILE), npz_bytes(
            entries, status=self.status, metadata=meta, layout=layout, run_id=run_id))
        text = json.dumps(summary, indent=2, allow_nan=False) + "\n"
        atomic_write(os.path.join(folder, SUMMARY_FILE), text.encode("utf-8"))
        return folder

    @classmethod
    def load(cls, folder: str) -> SimulationResult:
        """Read a folder written by :meth:`save`.

        Raises:
            RobotFileNotFound: no ``result.npz`` there.
            ResultFileDamaged: the file is damaged, truncated, or not a visadapt result.
        """
        path = os.path.join(folder, RESULT_FILE)
        if not os.path.isfile(path):
            raise RobotFileNotFound(path, what="simulation result")
        names = [f.name for f in fields(cls) if f.name not in ("status", "metadata", "x_d_task")]
        arrays, meta = read_npz(path, names, os.path.join(folder, SUMMARY_FILE),
                                optional=("x_d_task",))
        metadata = meta["metadata"]
        return cls(status=meta["status"], metadata=metadata, **arrays)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return _num(obj)
    return obj


def load(folder: str) -> SimulationResult:
    """Read a run folder (``result.npz`` + ``summary.json``) back into a result."""
    return SimulationResult.load(folder)
