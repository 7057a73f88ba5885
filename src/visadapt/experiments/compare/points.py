"""Several feature points in the comparison: the square marker and the realizable target.

The target and the rules live on the main path (:mod:`visadapt.experiments.scenarios.points`:
:func:`~visadapt.experiments.scenarios.points.pose_trajectory`, the least-squares rule; the per-joint
bound of Gamma_d at the task's joint speed in
:func:`visadapt.laws.tuning.dynamic_adaptation_gain`, applied by
:func:`~visadapt.experiments.scenarios.generic.arm_scenario` to any target with a ``joint_speed``).
"""

from __future__ import annotations

from ..scenarios.points import PoseTrajectory, pose_trajectory

__all__ = ["SQUARE_MARKER", "PoseTrajectory", "pose_trajectory"]

#: the four corners of a 12 cm square marker 10 cm in front of the tool [m]
SQUARE_MARKER = ((0.06, 0.06, 0.1), (-0.06, 0.06, 0.1), (-0.06, -0.06, 0.1), (0.06, -0.06, 0.1))
