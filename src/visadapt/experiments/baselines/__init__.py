"""Baselines the paper's laws are compared against, each a controller of the same contract.

One module each, with its reference, equations and assumptions in the docstring:
:mod:`.configured` (the paper's laws with adaptation off or with the true parameters),
:mod:`.ibvs` (classical IBVS), :mod:`.depth_dividing` (adaptive tracking through the inverse
of the estimated depth, with or without projection), :mod:`.broyden` (uncalibrated Broyden
Jacobian), :mod:`.torque_form` (computed torque on the estimated dynamics for any of the
velocity-level ones) and :mod:`.least_squares` (the paper's laws with a least-squares
reference, for 2N > n or rank-deficient stacks).
"""

from .broyden import Broyden
from .configured import adaptation_off, configured
from .depth_dividing import DepthDividing
from .ibvs import IBVS
from .torque_form import TorqueForm

__all__ = ["IBVS", "Broyden", "DepthDividing", "TorqueForm", "adaptation_off", "configured"]
