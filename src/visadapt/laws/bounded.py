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
from ..adaptation.inertial_set import tolerance_radius
from ..adaptation.leakage import leak_set
from ..adaptation.parameter_sets import KinematicBox
from ..errors import InvalidGain, InvalidParameterization
from ..regressors.inertial import physical_bounds


class Bounds(NamedTuple):
    """What :func:`bounds` gives a controller.

    Attributes:
        box: the kinematic estimates' :class:`KinematicBox` (None: none declared).
        leak_rate: sigma0 [1/s] of the switching-sigma leakage (0: off; the image gain alpha).
        leak_sets: the leakage's sets ``(a_d (2, p), a_z (2, m1), a_z_perp (2, m2))``, each a
            centre and half-widths (infinite: no set, no leak).
        project: the in-place projection of the stacked estimates after an Euler step (None:
            none), handed to the state (:attr:`~visadapt.laws.state.ControllerState.project`).
    """

    box: KinematicBox | None
    leak_rate: float
    leak_sets: tuple
    project: object


def _diagonal(G: np.ndarray, name: str) -> None:
    if G.size and np.any(G != np.diag(np.diag(G))):
        raise InvalidGain(name, "robust mode's parameter box and leakage need a diagonal gain "
                          "(the projection in the Gamma^-1 metric is then a clip)")


def _no_set(m: int) -> np.ndarray:
    return np.ascontiguousarray(np.stack([np.zeros(m), np.full(m, np.inf)]))


def dynamic_bounds(dynamics) -> np.ndarray | None:
    """Bounds ``|a_i| <= b_i`` on the dynamic estimates for every arm of this structure within
    the URDF's mass and size (:meth:`~visadapt.regressors.dynamic.DynamicRegressor.physical_bounds`);
    for user coordinates ``pi = T a + pi0`` with T of full column rank, ``a = T^+ (pi - pi0)``
    gives ``|a_i| <= sum_j |T^+_ij| (b_j + |pi0_j|)``. None: no bound known."""
    b = dynamics.physical_bounds()
    if b is not None or getattr(dynamics, "T", None) is None:
        return b
    full = np.tile(physical_bounds(dynamics.model), 2 if dynamics.split_gravity else 1)
    Tp = np.linalg.pinv(dynamics.T)
    if not np.allclose(Tp @ dynamics.T, np.eye(dynamics.T.shape[1]), atol=1e-9):
        return None
    return np.abs(Tp) @ (full + np.abs(dynamics.pi0))


def dynamic_box(dynamics, a0: np.ndarray, rb) -> tuple[np.ndarray, np.ndarray] | None:
    """``(lower, upper)``: the box ``inertial_tolerance`` x the URDF's body scales about the
    initial dynamic estimate ``a0`` (:mod:`visadapt.adaptation.inertial_set`), within the
    physical bounds (:func:`dynamic_bounds`); None: tolerance 0 or not mappable."""
    rho = float(getattr(rb, "inertial_tolerance", 0.0))
    r = tolerance_radius(dynamics, rho) if rho > 0 else None
    if r is None:
        return None
    a0 = np.asarray(a0, dtype=float)
    lo, hi = a0 - r, a0 + r
    b = dynamic_bounds(dynamics)
    if b is not None:
        lo, hi = np.maximum(lo, -b), np.minimum(hi, b)
    return np.ascontiguousarray(np.minimum(lo, a0)), np.ascontiguousarray(np.maximum(hi, a0))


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
    sets = [_no_set(ctrl.p), _no_set(ctrl.m1), _no_set(ctrl.m2)]
    if rb is None:
        if parameter_set is not None:
            raise InvalidParameterization("a parameter set is robust mode's; paper mode runs the "
                                          "published laws (robust=None)")
        return Bounds(None, 0.0, tuple(sets), dyn)
    box = parameter_set
    if box is not None:
        if not isinstance(box, KinematicBox):
            raise InvalidParameterization(f"parameter_set must be a KinematicBox, got {type(box).__name__}")
        if (box.lo_z.size, box.lo_perp.size) != (ctrl.m1, ctrl.m2):
            raise InvalidParameterization(f"parameter_set is for ({box.lo_z.size}, {box.lo_perp.size}) "
                                          f"kinematic parameters, the law has ({ctrl.m1}, {ctrl.m2})")
        if not box.contains(a0[ctrl._sl_z], a0[ctrl._sl_perp]):
            raise InvalidParameterization(_outside(box, a0[ctrl._sl_z], a0[ctrl._sl_perp]))
        _diagonal(gm.Gamma_z, "Gamma_z")
        _diagonal(gm.Gamma_perp, "Gamma_perp")
        sets[1], sets[2] = leak_set(box.lo_z, box.hi_z), leak_set(box.lo_perp, box.hi_perp)
    d_box = dynamic_box(ctrl.dynamics, a0[ctrl._sl_d], rb) if ctrl.uses_dynamics else None
    b = dynamic_bounds(ctrl.dynamics) if (ctrl.uses_dynamics and rb.leakage) else None
    if d_box is not None or b is not None:
        _diagonal(gm.Gamma_d, "Gamma_d")
    if rb.leakage and (d_box is not None or b is not None):
        sets[0] = leak_set(*d_box) if d_box is not None else leak_set(-b, b)
    project = dyn
    if box is not None or d_box is not None:
        clip = kernels("visadapt.adaptation.parameter_sets", ctrl.backend).clip_box
        part, part_d = ctrl._sl_kin, ctrl._sl_d
        lo, hi = (box.lower, box.upper) if box is not None else (None, None)

        def project(estimates: np.ndarray) -> None:
            if d_box is not None:
                clip(estimates[part_d], d_box[0], d_box[1])
            if dyn is not None:
                dyn(estimates)
            if box is not None:
                clip(estimates[part], lo, hi)

        project.set = getattr(dyn, "set", None)
        project.box = box
        project.dynamic_box = d_box
    return Bounds(box, float(gm.alpha) if rb.leakage else 0.0, tuple(sets), project)


def _outside(box: KinematicBox, a_z: np.ndarray, a_perp: np.ndarray) -> str:
    """The one-line refusal of initial estimates outside ``box``: the first coordinate out."""
    for name, a, lo, hi in (("a_z", a_z, box.lo_z, box.hi_z), ("a_perp", a_perp, box.lo_perp, box.hi_perp)):
        out = np.flatnonzero((a < lo) | (a > hi))
        if out.size:
            k = int(out[0])
            return (f"the initial kinematic estimates are outside the declared parameter set: "
                    f"{name}[{k}] = {a[k]:.6g}, valid [{lo[k]:.6g}, {hi[k]:.6g}] (start inside the set, "
                    f"or declare wider tolerances)")
    return "the initial kinematic estimates are outside the declared parameter set"
