"""The closed loop's own options: what the loop around a law does, not what the law does.

The law's options (damping, rank guard, normalisation, modifications, least squares) stay on
the law (:class:`~visadapt.laws.robust.Robustness`, read by the
:class:`~visadapt.laws.controller.Controller` only). The options here are read by the two
loops only (the simulator, :func:`visadapt.sim.simulate`, and the deployment loop,
:class:`visadapt.servo.ServoLoop`): the camera's latency compensation and image observer
(:mod:`visadapt.runtime.prediction`), the torque stop
(:meth:`~visadapt.runtime.guard.Guard.stop_torque`) and the reference governor.

Proof status (Theorem 1, V-dot <= 0): latency compensation is exact with exact estimates and
a bounded decaying perturbation otherwise; the observer is outside the proof (x is replaced
by an estimate); the torque stop changes nothing below its factor; the governor keeps the
proof while no torque is clipped (it only slows the reference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import InvalidGain

__all__ = ["LoopOptions"]


@dataclass(frozen=True)
class LoopOptions:
    """Options of the loop around a law; the defaults are the paper's loop (all off),
    :meth:`robust` is robust mode's.

    Attributes:
        predict_image: move every camera frame forward by the estimated image motion since
            its capture (latency compensation) and hand the law the model image velocity.
        observer_tau: time constant [s] of the image observer (with ``predict_image``, for
            a camera slower than the loop; 0: off).
        observer_bias: the observer also learns the model's image-velocity error.
        torque_stop: end the run when a torque command exceeds this many times its limit
            (torque plants with limits; 0: off).
        governor: command / effort-limit ratio in [0, 1) above which the reference slows
            (the reference governor, torque plants with finite limits; 0: off;
            :mod:`visadapt.sim.governor`).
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
        if not self.governor < 1.0:
            raise InvalidGain("governor", f"must be in [0, 1) (0: off), got {self.governor!r}")
        for name in ("predict_image", "observer_bias"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidGain(name, f"must be True or False, got {getattr(self, name)!r}")

    @classmethod
    def robust(cls, **changes) -> LoopOptions:
        """Robust mode's loop: latency compensation with a 50 ms observer that learns the
        model's velocity error, a torque stop at 10 x the limits, no governor; ``changes``
        override fields (e.g. ``governor=0.9``)."""
        return cls(**{**ROBUST_LOOP, **changes})


#: robust mode's loop options (:meth:`LoopOptions.robust`)
ROBUST_LOOP = dict(predict_image=True, observer_tau=0.05, observer_bias=True, torque_stop=10.0,
                   governor=0.0)
