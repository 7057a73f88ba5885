"""The closed loop's own options: what the loop around a law does, not what the law does.

The law's options (damping, rank guard, normalisation, modifications, least squares) stay on
the law (:class:`~visadapt.laws.robust.Robustness`, read by the
:class:`~visadapt.laws.controller.Controller` only). The options here are read by the two
loops only (the simulator, :func:`visadapt.sim.simulate`, and the deployment loop,
:class:`visadapt.servo.ServoLoop`): the camera's latency compensation and image observer
(:class:`~visadapt.runtime.prediction.Prediction`), the torque stop
(:meth:`~visadapt.runtime.guard.Guard.stop_torque`) and the reference governor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import InvalidGain

__all__ = ["LoopOptions"]


@dataclass(frozen=True)
class LoopOptions:
    """Options of the loop around a law; the defaults are the paper's loop (all off).

    Attributes:
        predict_image: move every camera frame forward by the estimated image motion since
            its capture (latency compensation) and hand the law the model image velocity.
        observer_tau: time constant [s] of the image observer (with ``predict_image``, for
            a camera slower than the loop; 0: off).
        observer_bias: the observer also learns the model's image-velocity error.
        torque_stop: end the run when a torque command exceeds this many times its limit
            (torque plants with limits; 0: off).
        governor: the reference governor's start fraction (torque plants with limits;
            0: off; :mod:`visadapt.sim.governor`).
    """

    predict_image: bool = False
    observer_tau: float = 0.0
    observer_bias: bool = False
    torque_stop: float = 0.0
    governor: float = 0.0

    def __post_init__(self):
        for name in ("observer_tau", "torque_stop", "governor"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v < 0:
                raise InvalidGain(name, f"must be a finite number >= 0, got {v!r}")
        for name in ("predict_image", "observer_bias"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidGain(name, f"must be True or False, got {getattr(self, name)!r}")

    @classmethod
    def robust(cls, robust) -> LoopOptions:
        """Robust mode's loop: the loop fields of a
        :class:`~visadapt.laws.robust.Robustness` (None: paper mode, all off)."""
        if robust is None:
            return cls()
        return cls(predict_image=bool(robust.predict_image),
                   observer_tau=float(robust.observer_tau),
                   observer_bias=bool(robust.observer_bias),
                   torque_stop=float(robust.torque_stop or 0.0),
                   governor=float(robust.governor or 0.0))
