"""Robust mode's bounded estimates for a controller: the projections after each Euler step
(the kinematic box, :mod:`visadapt.adaptation.parameter_sets`; the physically consistent
dynamic set, :mod:`visadapt.adaptation.consistency`), the switching-sigma leakage's radii
(:mod:`visadapt.adaptation.leakage`) and the start certificate
(:mod:`visadapt.laws.rank_certificate`).

Proof: the projections and the leakage keep V-dot <= 0 when the truth is in their sets (each
module says why); the certificate changes nothing, it refuses a start it cannot vouch for.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._numerics.jit import backend as kernels
from ..adaptation.consistency import projector
from ..adaptation.leakage import leak_radius
from ..adaptation.parameter_sets import KinematicBox
from ..errors import InvalidGain, InvalidParameterization


class Bounds(NamedTuple):
    """What :func:`bounds` gives a controller.

    Attributes:
        box: the kinematic estimates' :class:`KinematicBox` (None: none declared).
        leak_kinematic: ``(sigma0 [1/s], M0_z, M0_perp)`` of the kinematic rates (zeros: off).
        leak_dynamic: ``(sigma0 [1/s], M0_d)`` of the dynamic rates (zeros: off).
        project: the in-place projection of the stacked estimates after an Euler step (None:
            none), handed to the state (:attr:`~visadapt.laws.state.ControllerState.project`).
    """

    box: KinematicBox | None
    leak_kinematic: tuple
    leak_dynamic: tuple
    project: object


def _diagonal(G: np.ndarray, name: str) -> None:
    if G.size and np.any(G != np.diag(np.diag(G))):
        raise InvalidGain(name, "robust mode's parameter box and leakage need a diagonal gain "
                          "(the projection in the Gamma^-1 metric is then a clip)")


def bounds(ctrl, parameter_set) -> Bounds:
    """The :class:`Bounds` of controller ``ctrl`` (its robust options, gains, initial
    estimates and dynamics) with the declared ``parameter_set`` (a :class:`KinematicBox` or
    None). Paper mode: none of them (the published laws).

    Raises:
        InvalidParameterization: a set in paper mode, of the wrong size, or not containing
            the initial estimates; InvalidGain: a non-diagonal adaptation gain with the set or
            the leakage on."""
    rb, gm, a0 = ctrl.robust, ctrl.gain_matrices, ctrl.initial_estimates
    dyn = projector(rb, ctrl.dynamics, gm.Gamma_d, ctrl._sl_d, ctrl.backend) if ctrl.uses_dynamics else None
    if rb is None:
        if parameter_set is not None:
            raise InvalidParameterization("a parameter set is robust mode's; paper mode runs the "
                                          "published laws (robust=None)")
        return Bounds(None, (0.0, 0.0, 0.0), (0.0, 0.0), dyn)
    box = parameter_set
    if box is not None:
        if not isinstance(box, KinematicBox):
            raise InvalidParameterization(f"parameter_set must be a KinematicBox, got {type(box).__name__}")
        if (box.lo_z.size, box.lo_perp.size) != (ctrl.m1, ctrl.m2):
            raise InvalidParameterization(f"parameter_set is for ({box.lo_z.size}, {box.lo_perp.size}) "
                                          f"kinematic parameters, the law has ({ctrl.m1}, {ctrl.m2})")
        if not box.contains(a0[ctrl._sl_z], a0[ctrl._sl_perp]):
            raise InvalidParameterization("the initial kinematic estimates are outside the declared "
                                          "parameter set")
        _diagonal(gm.Gamma_z, "Gamma_z")
        _diagonal(gm.Gamma_perp, "Gamma_perp")
    sigma0 = float(gm.alpha) if rb.leakage else 0.0
    leak_k = (0.0, 0.0, 0.0)
    if box is not None and sigma0 > 0:
        leak_k = (sigma0, leak_radius(box.lo_z, box.hi_z, a0[ctrl._sl_z], gm.Gamma_z),
                  leak_radius(box.lo_perp, box.hi_perp, a0[ctrl._sl_perp], gm.Gamma_perp))
    leak_d = (0.0, 0.0)
    b = ctrl.dynamics.physical_bounds() if (ctrl.uses_dynamics and sigma0 > 0) else None
    if b is not None:
        _diagonal(gm.Gamma_d, "Gamma_d")
        leak_d = (sigma0, leak_radius(-b, b, a0[ctrl._sl_d], gm.Gamma_d))
    project = dyn
    if box is not None:
        clip = kernels("visadapt.adaptation.parameter_sets", ctrl.backend).clip_box
        lo, hi, part = box.lower, box.upper, ctrl._sl_kin

        def project(estimates: np.ndarray) -> None:
            if dyn is not None:
                dyn(estimates)
            clip(estimates[part], lo, hi)

        project.set = getattr(dyn, "set", None)
        project.box = box
    return Bounds(box, leak_k, leak_d, project)
