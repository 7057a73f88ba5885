"""A user's camera and drives as inputs: control rate, camera rate, latency, noise,
quantisation, lost frames and a torque-limit scale, from CLI flags or a scenario file's
``[sensing]`` section and ``[run] control_hz`` / ``torque_scale``, validated with typed errors.

* :func:`sensor_model` turns the flags (:func:`visadapt.cli.common.add_sensor_flags`) and the
  file's ``[sensing]`` values into a :class:`~visadapt.sim.SensorModel`;
* :func:`control_period` and :func:`integrator_step_for` turn ``--control-hz`` into a period
  and an RK4 step that divides it;
* :func:`scale_torque_limits` returns the scenario with its effort limits scaled.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError, InvalidTiming
from ..sim import SensorModel
from ..sim.plant import default_torque_limits

__all__ = ["sensor_model", "control_period", "integrator_step_for",
           "scale_torque_limits", "parse_burst", "SENSING_KEYS"]

#: keys of a scenario file's [sensing] section (the flags' names without the dashes)
SENSING_KEYS = {"camera_hz", "latency_frames", "noise_px", "quantize", "velocity",
                "velocity_filter", "dropout", "dropout_burst", "seed"}


def _number(value) -> float:
    """``float(value)``, NaN when it is not a number (then the caller's check names it)."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")


def _real(name: str, value, valid: str) -> float:
    """``float(value)`` for a setting called ``name``.

    Raises:
        InputError: not a real number (booleans and strings included); ``valid`` says what is.
    """
    number = _number(value)
    if isinstance(value, (bool, str)) or math.isnan(number):
        raise InputError(f"{name} must be {valid}, got {value!r}")
    return number


def parse_burst(text) -> tuple[float, float] | None:
    """``"START,DURATION"`` [s] (or a 2-sequence) -> ``(start, duration)``; None stays None.

    Raises:
        InputError: not two numbers, start < 0 or duration <= 0.
    """
    if text is None:
        return None
    parts = text.split(",") if isinstance(text, str) else list(text)
    try:
        start, dur = (float(p) for p in parts)
    except (TypeError, ValueError):
        raise InputError(f"dropout burst must be START,DURATION in seconds (e.g. 5,0.5), got "
                         f"{text!r}") from None
    if not (math.isfinite(start) and math.isfinite(dur) and start >= 0 and dur > 0):
        raise InputError(f"dropout burst must have START >= 0 and DURATION > 0 [s], got {text!r}")
    return start, dur


def sensor_model(*, noise_px=0.0, quantize=False, camera_hz=None, latency_frames=0,
                 velocity="model", velocity_filter=None, dropout=0.0, dropout_burst=None,
                 seed=0):
    """The :class:`~visadapt.sim.SensorModel` of these settings, or ``None`` when they
    describe the ideal camera.

    Raises:
        InvalidTiming: a camera rate that is not a positive finite number [Hz].
        InputError: bad noise, latency, velocity mode, dropout fraction or burst.
    """
    if camera_hz is not None:
        hz = _number(camera_hz)
        if not (math.isfinite(hz) and hz > 0) or isinstance(camera_hz, bool):
            raise InvalidTiming(f"camera rate must be a positive number of Hz, got {camera_hz!r}")
    if isinstance(latency_frames, float) and latency_frames.is_integer():
        latency_frames = int(latency_frames)
    burst = parse_burst(dropout_burst)
    kw = dict(noise_px=_real("noise_px", noise_px, "a number of pixels >= 0"),
              quantize=bool(quantize),
              frame_period=None if camera_hz is None else 1.0 / float(camera_hz),
              latency_frames=latency_frames, velocity=velocity,
              dropout=_real("dropout", dropout, "a fraction in [0, 1)"),
              dropout_burst=burst, seed=seed)
    if velocity_filter is not None:
        kw["velocity_filter"] = _real("velocity_filter", velocity_filter,
                                      "a time constant in seconds")
    model = SensorModel(**kw)
    return None if model.ideal else model


def control_period(control_hz) -> float | None:
    """``1 / control_hz`` [s] (None stays None).

    Raises:
        InvalidTiming: not a positive finite rate, or above 20 kHz.
    """
    if control_hz is None:
        return None
    hz = _number(control_hz)
    if not (math.isfinite(hz) and 0 < hz <= 20000.0):
        raise InvalidTiming(f"control rate must be in (0, 20000] Hz, got {control_hz!r}")
    return 1.0 / hz


def integrator_step_for(period: float, step: float = 0.001) -> float:
    """The largest RK4 step <= ``step`` [s] that divides the control ``period`` [s].

    Raises:
        InvalidTiming: a period or step that is not positive and finite, or a period of
            more than 1e9 steps.
    """
    ratio = _number(period) / _number(step)
    if not (math.isfinite(ratio) and 0 < ratio <= 1e9 and _number(step) > 0):
        raise InvalidTiming(f"control period {period!r} s and integrator step {step!r} s: the "
                            "period must be a positive finite number of seconds, at most 1e9 "
                            "steps")
    n = max(1, math.ceil(ratio - 1e-9))
    return period / n


def scale_torque_limits(scenario, scale):
    """``scenario`` with its torque limits (its own, else the URDF's effort limits, also for
    a scenario that applies none such as the paper's) times ``scale`` (None: unchanged).

    Raises:
        InputError: scale not in (0, 10], or an arm without finite effort limits.
    """
    if scale is None:
        return scenario
    s = _number(scale)
    if not (math.isfinite(s) and 0 < s <= 10):
        raise InputError(f"torque scale must be in (0, 10], got {scale!r}")

    own = scenario.torque_limits
    own = None if own is None or own is False else np.asarray(own, dtype=float)
    base = own if own is not None else default_torque_limits(scenario.robot.model)
    if not np.isfinite(base).any():
        raise InputError(f"torque scale {s:g}: the arm '{getattr(scenario.robot, 'name', 'robot')}' has no finite "
                         "effort limits to scale; valid: a URDF with <limit effort=...>")
    return scenario.with_(torque_limits=base * s)
