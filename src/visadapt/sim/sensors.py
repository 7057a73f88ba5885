"""The camera as a sensor: the true image measurement (:class:`~visadapt.camera.features.FeatureMeasurement`,
eqs. 1, 4), plus optional realism.

Realism (:class:`SensorModel`, everything off by default, seeded): Gaussian pixel noise,
rounding to integer pixels, a camera frame rate of any value (frames are timestamped at
``j * frame_period`` and held between control instants; a frame is captured at the first
control instant at or after its timestamp), a latency of k frames, lost frames (a random
fraction and one burst: the marker is not found), and the image velocity estimated by a
low-pass filtered finite difference of the delivered measurements instead of the true model.

A lost frame is a normal output, not an error: while the delivered frame is a lost one the
sensor returns NaN for ``x`` and ``dx`` (the loop then predicts, see
:mod:`visadapt.sim.loop`). The first frame is never lost (the run starts with the
marker found).
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InputError, InvalidTiming

__all__ = ["SensorModel", "CameraSensor"]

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
