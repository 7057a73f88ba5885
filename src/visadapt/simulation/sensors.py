"""The camera as a sensor: the true image measurement, plus optional realism.

The true measurement of feature point i, attached at offset c_i to the end-effector frame:

.. math::  r_i = p_f + R_f c_i,\\quad \\dot r_i = v_f + \\omega_f \\times (r_i - p_f),\\quad
           x_i = \\frac{1}{z_i} [D r_i + b]_{1:2},\\quad
           \\dot x_i = \\frac{1}{z_i} N(x_i)\\, \\dot r_i \\quad (eqs. 1, 4)

with the frame velocity ``(v_f, omega_f)`` from ``pin.getFrameVelocity(..., LOCAL_WORLD_ALIGNED)``.

Realism (:class:`SensorModel`, everything off by default, seeded): Gaussian pixel noise,
rounding to integer pixels, a camera frame rate of any value (frames are timestamped at
``j * frame_period`` and held between control instants; a frame is captured at the first
control instant at or after its timestamp), a latency of k frames, lost frames (a random
fraction and one burst: the marker is not found), and the image velocity estimated by a
low-pass filtered finite difference of the delivered measurements instead of the true model.

A lost frame is a normal output, not an error: while the delivered frame is a lost one the
sensor returns NaN for ``x`` and ``dx`` (the loop then predicts, see
:mod:`visadapt.simulation.loop`). The first frame is never lost (the run starts with the
marker found).
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass

import numpy as np
import pinocchio as pin

from .._jit import compiled, kernel, numba_available
from ..errors import InputError, InvalidTiming

__all__ = ["SensorModel", "FeatureMeasurement", "CameraSensor"]

_VELOCITY_MODES = ("model", "difference")


@dataclass(frozen=True)
class SensorModel:
    """What the camera delivers to the controller. The default is the ideal sensor.

    Attributes:
        noise_px: standard deviation of Gaussian noise added to each image coordinate [px].
        quantize: round the (noisy) image coordinates to integer pixels.
        frame_period: camera frame period [s], any positive value (frames are timestamped
            ``j * frame_period`` and held). ``None``: one frame per control period.
        latency_frames: k >= 0: the frame delivered is the one captured k frames before the
            latest capture (the first frame is delivered until k frames have been captured).
        velocity: ``"model"``: the true image velocity ``N(x) rdot / z`` at the capture instant
            of the delivered frame (no noise); ``"difference"``: a finite difference of
            consecutive delivered frames, low-pass filtered (zero until two frames differ).
        velocity_filter: time constant of the first-order low-pass on the finite difference
            [s]; 0 means the raw difference.
        seed: seed of the noise generator (each simulation restarts it: runs are reproducible).
        dropout: fraction of frames lost at random, in [0, 1) (a seeded stream of its own:
            the noise of the frames that arrive does not change with it).
        dropout_burst: ``(start, duration)`` [s]: every frame captured in
            ``start <= t < start + duration`` is lost (the marker is occluded); ``None``: none.
    """

    noise_px: float = 0.0
    quantize: bool = False
    frame_period: float | None = None
    latency_frames: int = 0
    velocity: str = "model"
    velocity_filter: float = 0.01
    seed: int | None = 0
    dropout: float = 0.0
    dropout_burst: tuple[float, float] | None = None

    def __post_init__(self):
        if not (np.isfinite(self.noise_px) and self.noise_px >= 0):
            raise InputError(f"sensor noise_px must be >= 0, got {self.noise_px!r}")
        if self.frame_period is not None and not (
            np.isfinite(self.frame_period) and self.frame_period > 0
        ):
            raise InvalidTiming(f"sensor frame_period must be > 0, got {self.frame_period!r}")
        lat = self.latency_frames
        if (isinstance(lat, bool) or not isinstance(lat, int | float | np.integer)
                or not np.isfinite(lat) or int(lat) != lat or lat < 0):
            raise InputError(f"sensor latency_frames must be an integer >= 0, got "
                             f"{self.latency_frames!r}")
        if self.velocity not in _VELOCITY_MODES:
            raise InputError(f"sensor velocity must be one of {_VELOCITY_MODES}, got "
                             f"{self.velocity!r}")
        if not (np.isfinite(self.velocity_filter) and self.velocity_filter >= 0):
            raise InputError(f"sensor velocity_filter must be >= 0, got {self.velocity_filter!r}")
        try:
            drop = float(self.dropout)
        except (TypeError, ValueError):
            drop = float("nan")
        if not (0.0 <= drop < 1.0):
            raise InputError(f"sensor dropout must be a fraction in [0, 1), got {self.dropout!r}")
        if self.dropout_burst is not None:
            try:
                b0, b1 = (float(v) for v in self.dropout_burst)
            except (TypeError, ValueError):
                b0 = b1 = float("nan")
            if not (np.isfinite(b0) and np.isfinite(b1) and b0 >= 0 and b1 > 0):
                raise InputError("sensor dropout_burst must be (start >= 0, duration > 0) in "
                                 f"seconds, got {self.dropout_burst!r}")

    @property
    def ideal(self) -> bool:
        """Whether the sensor delivers the true x and dx at every control instant."""
        return (
            self.noise_px == 0
            and not self.quantize
            and self.frame_period is None
            and self.latency_frames == 0
            and self.velocity == "model"
            and self.dropout == 0
            and self.dropout_burst is None
        )

    def to_dict(self) -> dict:
        """The settings as a plain dict (units as the attributes: px, s, frames)."""
        d = asdict(self)
        if d["dropout_burst"] is not None:
            d["dropout_burst"] = [float(v) for v in d["dropout_burst"]]
        return d


class FeatureMeasurement:
    """True image points, velocities and depths of a robot's feature points.

    Reuses one ``pin.Data``; call :meth:`__call__` with the true state.
    """

    def __init__(self, robot, camera):
        self.model = robot.model
        self.data = robot.model.createData()
        self.frame_id = robot.frame_id
        self.features = np.asarray(robot.features, dtype=float)
        self.n = self.features.shape[0]
        D = camera.D
        self._D_T = D.T.copy()  # (3, 3): rows @ D^T gives [D r]
        self._D2_T = D[:2].T.copy()  # (3, 2)
        self._d3 = D[2].copy()
        self._b = camera.b.copy()
        self._lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        self._compiled = (compiled()["visadapt.simulation.sensors"]._measure
                          if numba_available() else None)
        if self._compiled is not None:  # compile / load the kernel now, not in a control loop
            self(pin.neutral(self.model), np.zeros(self.model.nv))

    def positions(self, q) -> np.ndarray:
        """Feature positions ``(N, 3)`` in the base frame [m]."""
        pin.framesForwardKinematics(self.model, self.data, q)
        oMf = self.data.oMf[self.frame_id]
        return oMf.translation + self.features @ oMf.rotation.T

    def __call__(self, q, v) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x (2N,) [px], dx (2N,) [px/s], z (N,) [m])`` at joint state (q, v).

        Points at or behind the camera (z <= 0) give meaningless x; the caller checks z.
        """
        model, data, fid = self.model, self.data, self.frame_id
        if self._compiled is not None:  # the same arithmetic as loops, compiled
            pin.forwardKinematics(model, data, q, v)
            oMf = pin.updateFramePlacement(model, data, fid)
            vel = pin.getFrameVelocity(model, data, fid, self._lwa)
            x = np.empty(2 * self.n)
            dx = np.empty(2 * self.n)
            z = np.empty(self.n)
            self._compiled(oMf.homogeneous, vel.vector, self.features, self._D_T, self._b, x, dx, z)
            return x, dx, z
        return self._measure_numpy(q, v)

    def _measure_numpy(self, q, v) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        model, data, fid = self.model, self.data, self.frame_id
        pin.forwardKinematics(model, data, q, v)
        oMf = pin.updateFramePlacement(model, data, fid)
        vel = pin.getFrameVelocity(model, data, fid, self._lwa)
        arm = self.features @ oMf.rotation.T  # (N, 3): r_i - p_f
        r = arm + oMf.translation
        h = r @ self._D_T + self._b
        z = h[:, 2]
        x = h[:, :2] / z[:, None]
        rdot = arm @ pin.skew(vel.angular).T + vel.linear  # v + w x (r - p)
        dx = (rdot @ self._D2_T - x * (rdot @ self._d3)[:, None]) / z[:, None]
        return x.ravel(), dx.ravel(), z


@kernel
def _measure(Hf, twist, features, D_T, b, x, dx, z):
    """:meth:`FeatureMeasurement._measure_numpy` as loops: Hf (4, 4) frame placement, twist
    [v; w] (LOCAL_WORLD_ALIGNED), D_T = D^T, b; writes x, dx (2N,) and z (N,)."""
    w0, w1, w2 = twist[3], twist[4], twist[5]
    for k in range(features.shape[0]):
        c0, c1, c2 = features[k, 0], features[k, 1], features[k, 2]
        a0 = Hf[0, 0] * c0 + Hf[0, 1] * c1 + Hf[0, 2] * c2  # r - p = R c
        a1 = Hf[1, 0] * c0 + Hf[1, 1] * c1 + Hf[1, 2] * c2
        a2 = Hf[2, 0] * c0 + Hf[2, 1] * c1 + Hf[2, 2] * c2
        r0, r1, r2 = a0 + Hf[0, 3], a1 + Hf[1, 3], a2 + Hf[2, 3]
        d0 = twist[0] + (w1 * a2 - w2 * a1)  # rdot = v + w x (r - p)
        d1 = twist[1] + (w2 * a0 - w0 * a2)
        d2 = twist[2] + (w0 * a1 - w1 * a0)
        h0 = r0 * D_T[0, 0] + r1 * D_T[1, 0] + r2 * D_T[2, 0] + b[0]
        h1 = r0 * D_T[0, 1] + r1 * D_T[1, 1] + r2 * D_T[2, 1] + b[1]
        h2 = r0 * D_T[0, 2] + r1 * D_T[1, 2] + r2 * D_T[2, 2] + b[2]
        xu, xv = h0 / h2, h1 / h2
        p0 = d0 * D_T[0, 0] + d1 * D_T[1, 0] + d2 * D_T[2, 0]
        p1 = d0 * D_T[0, 1] + d1 * D_T[1, 1] + d2 * D_T[2, 1]
        p2 = d0 * D_T[0, 2] + d1 * D_T[1, 2] + d2 * D_T[2, 2]
        x[2 * k] = xu
        x[2 * k + 1] = xv
        dx[2 * k] = (p0 - xu * p2) / h2
        dx[2 * k + 1] = (p1 - xv * p2) / h2
        z[k] = h2


class CameraSensor:
    """Turns the true measurement at control instant k into what the controller receives.

    Args:
        model: the sensor settings (``None``: ideal).
        control_period: control period [s]. A frame period that is an integer multiple of it
            gives a frame every ``frame_steps`` instants exactly; any other value is
            timestamped (frame j at ``j * frame_period``) and captured at the first instant at
            or after its timestamp.

    Attributes:
        frames: frames captured so far; dropped: of them, lost; missing_steps: control
            instants at which the delivered frame was a lost one (x, dx returned as NaN).
        delivered_k: the control instant at which the delivered frame was captured (its age
            is the latency plus the hold; ``None`` while it is a lost one).
    """

    def __init__(self, model: SensorModel | None, control_period: float):
        self.model = model if model is not None else SensorModel()
        self.control_period = float(control_period)
        fp = self.model.frame_period
        self.frame_steps = None  # integer frame period in instants, when it is one
        if fp is None:
            self.frame_steps = 1
        else:
            ratio = fp / self.control_period
            steps = int(round(ratio))
            if steps >= 1 and abs(ratio - steps) <= 1e-9 * max(1.0, ratio):
                self.frame_steps = steps
        self.frame_time = (self.frame_steps * self.control_period if self.frame_steps
                           else float(fp))
        self.ideal = self.model.ideal
        self.reset()

    def reset(self) -> None:
        """Forget all frames and restart the noise and dropout generators."""
        self.rng = np.random.default_rng(self.model.seed)
        seed = self.model.seed
        self._drop_rng = np.random.default_rng(None if seed is None else [int(seed), 12])
        self._buffer: deque = deque(maxlen=self.model.latency_frames + 1)
        self._x = None
        self._dx = None
        self._x_prev = None
        self._t_prev = None
        self._dx_filt = None
        self._last_frame = -1
        self.delivered_k = 0  # control instant the delivered frame was captured at (None: lost)
        self.frames = 0
        self.dropped = 0
        self.missing_steps = 0

    def _frame_index(self, k: int) -> int:
        """Index of the latest frame captured by control instant k."""
        if self.frame_steps is not None:
            return k // self.frame_steps
        return int(np.floor(k * self.control_period / self.frame_time + 1e-9))

    def _lost(self, j: int) -> bool:
        """Whether frame j (timestamp ``j * frame_time``) is lost (never frame 0)."""
        m = self.model
        lost = False
        if m.dropout > 0:  # one draw per frame, whatever else happens to it
            lost = bool(self._drop_rng.random() < m.dropout)
        if m.dropout_burst is not None:
            t0, dur = m.dropout_burst
            tj = j * self.frame_time
            lost = lost or (t0 <= tj < t0 + dur)
        return lost and j > 0

    def __call__(self, k: int, x_true: np.ndarray, dx_true: np.ndarray):
        """Measurement ``(x, dx)`` delivered at control instant k (t = k * control_period);
        both NaN while the delivered frame is a lost one."""
        if self.ideal:
            return x_true, dx_true
        m = self.model
        j = self._frame_index(k)
        if j > self._last_frame or self._x is None:
            self._last_frame = j
            xc = x_true.copy()
            if m.noise_px > 0:  # drawn for lost frames too: the arriving frames' noise is
                xc += self.rng.normal(0.0, m.noise_px, xc.shape)  # the same with dropouts
            if self._lost(j):
                self.dropped += 1
                self._buffer.append(None)
            else:
                if m.quantize:
                    xc = np.round(xc)
                self._buffer.append((xc, dx_true.copy(), j * self.frame_time, k))
            self.frames += 1
            self._deliver(self._buffer[0])
        if self._x is None or not np.isfinite(self._x[0]):
            self.missing_steps += 1
        return self._x, self._dx

    def _deliver(self, frame) -> None:
        """Make ``frame`` ``(x, dx_model, timestamp)`` (or ``None``: lost) the delivered one."""
        m = self.model
        if frame is None:
            self._x = np.full(self._x.shape, np.nan)  # frame 0 is never lost: _x exists
            self._dx = self._x.copy()
            self.delivered_k = None
            return
        x_new, dx_model, t_new, self.delivered_k = frame
        if m.velocity == "model":
            dx_new = dx_model
        else:
            if self._x_prev is None:
                dx_new = np.zeros_like(x_new)
            else:
                gap = t_new - self._t_prev  # a frame period, or more after lost frames
                if gap <= 0 or (self.frame_steps is not None
                                and not (m.dropout or m.dropout_burst)):
                    # the same frame again (latency: the first frame until k are captured),
                    # or a periodic camera: one frame period, as before (bit-identical)
                    gap = self.frame_time
                raw = (x_new - self._x_prev) / gap
                tau = m.velocity_filter
                alpha = 1.0 if tau == 0 else 1.0 - np.exp(-gap / tau)
                dx_new = self._dx_filt + alpha * (raw - self._dx_filt)
            self._x_prev = x_new
            self._t_prev = t_new
            self._dx_filt = dx_new
        self._x, self._dx = x_new, dx_new
