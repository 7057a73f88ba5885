"""Resource limits checked before anything is allocated (a clear error instead of a 7 TiB
allocation or an hour-long build).

:func:`check_run_size` bounds a scenario's recorded memory (rows x columns x 8 bytes, rows =
duration / control period) by :data:`MAX_RECORD_BYTES` and its RK4 steps (duration /
integrator step) by :data:`MAX_INTEGRATOR_STEPS`. Joint and feature counts are bounded where
the robot is built (:data:`visadapt.model.robot.MAX_DOF`, :data:`visadapt.model.robot.MAX_FEATURES`).
"""

from __future__ import annotations

import math

from ..errors import InvalidTiming, ResourceLimit

#: Largest recorded run [bytes] (2 GiB).
MAX_RECORD_BYTES = 2 * 1024**3
#: Most RK4 steps in one run (about an hour of wall time on the Panda).
MAX_INTEGRATOR_STEPS = 50_000_000


def check_run_size(scenario, duration: float | None = None) -> None:
    """Raise :class:`ResourceLimit` (or :class:`InvalidTiming`) if ``scenario`` would record
    more than :data:`MAX_RECORD_BYTES` or take more than :data:`MAX_INTEGRATOR_STEPS`
    (``duration`` [s], default the scenario's)."""
    duration = scenario.duration if duration is None else duration
    for name, v in (("duration", duration), ("control_period", scenario.control_period),
                    ("integrator_step", scenario.integrator_step)):
        if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise InvalidTiming(f"{name} must be a positive finite number of seconds, got {v!r}")
    rows = duration / scenario.control_period + 1
    robot = scenario.robot
    n, nq, two_n = robot.nv, robot.nq, 2 * robot.n_features
    n_est = scenario.image.m1 + scenario.image.m2 + getattr(scenario.dynamics, "p", 0)
    cols = nq + 6 * n + 6 * two_n + 2 * robot.n_features + 2 * n_est + 3
    size = rows * cols * 8
    if size > MAX_RECORD_BYTES:
        raise ResourceLimit("the recorded run", f"{size / 1e9:.3g} GB ({rows:.3g} control periods)",
                            f"{MAX_RECORD_BYTES / 1e9:.3g} GB",
                            "shorten --duration or lengthen the control period")
    steps = duration / scenario.integrator_step
    if steps > MAX_INTEGRATOR_STEPS:
        raise ResourceLimit("the number of integrator steps", f"{steps:.3g}", f"{MAX_INTEGRATOR_STEPS:.3g}",
                            "shorten the duration or lengthen the integrator step")
