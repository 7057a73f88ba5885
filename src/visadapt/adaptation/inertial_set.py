"""The dynamic estimates' set from the URDF's own body scales: each body's ten inertial
parameters within a declared fraction of that body's scale of the initial estimate.

The physical bounds of :func:`visadapt.regressors.inertial.physical_bounds` hold for *any* arm
of the structure (``|m| <= M``, ``|I| <= M L^2``, the whole arm's mass M and size L), so on a
light link they are tens of times its parameters, and the switching leakage on them
(:mod:`.leakage`) never acts while noise drives the estimates inside. The URDF says more: body
i has mass ``m_i`` and its mass lies at the root-mean-square distance
``r_i = sqrt(|c_i|^2 + tr(I_c,i) / (2 m_i))`` from its joint origin. Its scale is

    s_i = (m_i,  m_i r_i (x3),  2 m_i r_i^2 (x6))     [kg, kg m, kg m^2],

in :data:`~visadapt.regressors.inertial.PARAMETER_NAMES` order, and every one of its ten
parameters is at most its scale in size (``|m c_a| <= m |c| <= m r``; the inertia about the
origin ``I_o`` is positive semi-definite with ``tr I_o = 2 m r^2``, so ``|I_ab| <= tr I_o``;
a physical body has ``|I_ab| <= tr I_o / 2``, a planar model such as the paper's need not).
The declared tolerance rho (``Robustness.inertial_tolerance``) says the true
parameters are within ``rho s_i`` of the initial estimate's, coordinate by coordinate:
``|pi_j - pi0_j| <= rho s_j``. A seeded +-30 % perturbation of every mass and inertia is
inside at rho = 0.3; an initial estimate of half the parameters (the scenarios' default
wrong estimate) at rho = 0.5; an initial estimate of zero at rho = 1.

In the law's coordinates ``a = B pi`` (base parameters, ``B`` the base map; full coordinates
``B = 1``; user coordinates have no such box) the set is the box
``|a_i - a0_i| <= sum_j |B_ij| rho s_j``, which contains the true a whenever the true pi is in
the tolerance (the image of a box under a linear map lies in the box of the absolute map).

**What it does to Theorem 1: kept while the truth is in the box.** The controllers project
the dynamic estimates onto it after each Euler step (:mod:`visadapt.laws.bounded`): with a
diagonal Gamma_d the projection in the ``Gamma_d^-1`` metric is the clip, and the projection
onto a convex set containing the true a_d lowers V1 by at least the squared correction (the
projection theorem, as for the kinematic box of :mod:`.parameter_sets`); it is also the
switching leakage's set (:mod:`.leakage`). With the truth outside (a tolerance declared too
small) the projection may move the estimates away from it, and V1-dot <= 0 is not shown.
"""

from __future__ import annotations

import numpy as np

from ..regressors.inertial import pin_model

__all__ = ["body_scales", "tolerance_radius"]


def body_scales(model) -> np.ndarray:
    """The scale ``s`` (10 per body, :data:`~visadapt.regressors.inertial.PARAMETER_NAMES`
    order) of every body of ``model`` (module docstring); 0 for a massless body."""
    model = pin_model(model)
    out = np.zeros(10 * (model.njoints - 1))
    for j in range(1, model.njoints):
        Y = model.inertias[j]
        m = float(Y.mass)
        if m <= 0.0:
            continue
        c = np.asarray(Y.lever, dtype=float)
        r = float(np.sqrt(c @ c + np.trace(np.asarray(Y.inertia)) / (2.0 * m)))
        out[10 * (j - 1):10 * j] = m * np.array([1.0, r, r, r, *(2.0 * r * r,) * 6])
    return out


def tolerance_radius(dynamics, rho: float) -> np.ndarray | None:
    """Half-widths ``sum_j |B_ij| rho s_j`` (module docstring) of the box about the initial
    dynamic estimate in ``dynamics``' coordinates (a :class:`~visadapt.regressors.dynamic.
    DynamicRegressor`: base or full); None for user coordinates, which map onto the full
    parameters rather than from them: their model's body scales need not bound the truth
    (the paper's arm: its published a_d are not those of the regressor's model)."""
    if getattr(dynamics, "coordinates", None) not in ("base", "full"):
        return None
    s = float(rho) * np.tile(body_scales(dynamics.model), 2 if dynamics.split_gravity else 1)
    base = getattr(dynamics, "base_map", None)
    return s if base is None else np.abs(base) @ s
