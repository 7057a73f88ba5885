"""Every method of the comparison, by name, built from one scenario with the same settings.

A method is a function ``scenario -> controller``. Every method takes its gains from the
scenario and nothing else: the error gain alpha, K, Gamma_d, Gamma_z and Gamma_perp of the
paper's law it is closest to (``scenario.gains_for(law)``: the kinematic scheme's for the
velocity-level baselines, the inverse-Jacobian-like law's for the torque forms), the same
initial estimates and the same target. What a method needs beyond that is a priori
knowledge it assumes, named in :data:`METHODS` and written into the output
(:func:`settings`): the true parameters (calibrated, true-depth IBVS, Broyden from the true
Jacobian), a nominal depth and a lower depth bound (the depth-dividing law and its projection).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ...errors import InputError
from ..baselines import IBVS, Broyden, DepthDividing, TorqueForm, configured
from ..baselines.base import ImageModel
from ..baselines.least_squares import least_squares_controller

PAPER_LAWS = ("inverse-jacobian", "transpose-jacobian", "kinematic")
#: the projection's lower depth bound as a fraction of the smallest true depth at q(0)
Z_MIN_FRACTION = 0.5


@dataclass(frozen=True)
class Method:
    """One method: what it is, the a priori knowledge it uses, and how to build it.

    ``scenario_loop``: the method runs in the scenario's loop
    (:attr:`~visadapt.experiments.scenarios.base.Scenario.loop_options`: robust mode's
    latency compensation, observer and torque stop), as the paper's laws and their variants
    do; the baselines run in the plain loop (all off)."""

    name: str
    description: str
    assumes: str
    build: object  # (scenario) -> controller
    scenario_loop: bool = False


def true_depths(scenario) -> np.ndarray:
    """True depths of the feature points at q(0) [m]."""
    return np.asarray(scenario.camera.depth(scenario.robot.feature_positions(scenario.q0)), float)


def _matrices(scenario, law: str):
    sc = scenario
    return sc.gains_for(law).matrices(sc.robot.nv, 2 * sc.robot.n_features, sc.dynamics.p,
                                      sc.image.m1, sc.image.m2)


def _paper(kind):
    """The paper's law with eq. 22's own reference (the scenario's least-squares option,
    which the ``-ls`` methods stand for, off)."""
    def build(sc):
        if sc.mode == "robust" and sc.robust.least_squares:
            sc = sc.with_(robust=replace(sc.robust, least_squares=False))
        return sc.controller(kind)
    return build


def _configured(kind, variant):
    def build(sc):
        return configured(kind, variant, sc.image, sc.dynamics, sc.gains_for(kind),
                          a_z_hat=sc.a_z_hat0, a_zperp_hat=sc.a_zperp_hat0, a_d_hat=sc.a_d_hat0,
                          a_z=sc.a_z, a_zperp=sc.a_zperp, a_d=sc.a_d,
                          robust=sc.robust if sc.mode == "robust" else None)
    return build


def _ibvs(depth, torque=False):
    def build(sc):
        G = _matrices(sc, "kinematic")
        controller = IBVS(sc.image, a_z_hat=sc.a_z_hat0, a_zperp_hat=sc.a_zperp_hat0, alpha=G.alpha,
                   depth=depth, a_z_true=sc.a_z)
        if depth == "true":
            controller.name = "ibvs-true-depth"
        if not torque:
            return controller
        Gt = _matrices(sc, "inverse-jacobian")
        return TorqueForm(controller, sc.dynamics, a_d_hat=sc.a_d_hat0, K=Gt.K, Gamma_d=0.0)
    return build


def _depth_dividing(projected, torque=False):
    def build(sc):
        G = _matrices(sc, "kinematic")
        z0 = true_depths(sc)
        controller = DepthDividing(sc.image, a_z_hat=sc.a_z_hat0, a_zperp_hat=sc.a_zperp_hat0,
                            alpha=G.alpha, Gamma_z=G.Gamma_z, Gamma_perp=G.Gamma_perp,
                            depth_scale=float(np.mean(z0)),
                            z_min=Z_MIN_FRACTION * float(np.min(z0)) if projected else None)
        if not torque:
            return controller
        Gt = _matrices(sc, "inverse-jacobian")
        return TorqueForm(controller, sc.dynamics, a_d_hat=sc.a_d_hat0, K=Gt.K, Gamma_d=Gt.Gamma_d)
    return build


def initial_jacobian(sc, true: bool = False) -> np.ndarray:
    """The image Jacobian ``Z^-1 (J_perp - X J_z)`` (2N, n) [px/rad] at q(0), x(0) of the
    initial estimates (or of the true parameters)."""
    m = ImageModel(sc.image)
    A, JA, _, _ = m.features(sc.q0)
    x0 = sc.camera.project(sc.robot.feature_positions(sc.q0), check=False).ravel()
    w = m.weights(*((sc.a_z, sc.a_zperp) if true else (sc.a_z_hat0, sc.a_zperp_hat0)))
    return m.overall_jacobian(JA, w, x0, m.depth(A, w))


def _broyden(true):
    def build(sc):
        G = _matrices(sc, "kinematic")
        controller = Broyden(initial_jacobian(sc, true), sc.robot.nq, alpha=G.alpha)
        controller.name = "broyden-true-init" if true else "broyden"
        return controller
    return build


def _least_squares(kind):
    def build(sc):
        return least_squares_controller(
            kind, sc.image, sc.dynamics, gains=sc.gains_for(kind), a_z_hat=sc.a_z_hat0,
            a_zperp_hat=sc.a_zperp_hat0, a_d_hat=sc.a_d_hat0,
            robust=sc.robust if sc.mode == "robust" else None)
    return build



def _registry() -> dict[str, Method]:
    m = {}
    for k in PAPER_LAWS:
        m[k] = Method(k, f"the paper's {k} law (eqs. 22-31 / 35-38 / 39)", "-", _paper(k), True)
        m[f"{k}-frozen"] = Method(f"{k}-frozen", f"{k}, adaptation off (Gamma = 0)", "-",
                                  _configured(k, "frozen"), True)
        m[f"{k}-calibrated"] = Method(f"{k}-calibrated", f"{k} with the true parameters",
                                      "true a_z, a_z_perp, a_d", _configured(k, "calibrated"), True)
    m["ibvs"] = Method("ibvs", "classical IBVS, estimated Jacobian and depth (Espiau 1992)", "-",
                       _ibvs("estimated"))
    m["ibvs-true-depth"] = Method("ibvs-true-depth", "classical IBVS with the true depth",
                                  "true depth z(q)", _ibvs("true"))
    m["ibvs-torque"] = Method("ibvs-torque", "IBVS through computed torque on the estimated "
                              "dynamics", "-", _ibvs("estimated", torque=True))
    m["depth-dividing"] = Method("depth-dividing", "adaptive tracking dividing by z^ "
                                 "(Wang2007_TRO / Cheah2007_ICRA style), no projection",
                                 "nominal depth z_s (gain scale)", _depth_dividing(False))
    m["depth-dividing-projected"] = Method(
        "depth-dividing-projected", "the same with projection of z^ onto [z_min, inf)",
        f"nominal depth z_s, z_min = {Z_MIN_FRACTION} min z(q0)", _depth_dividing(True))
    m["depth-dividing-torque"] = Method(
        "depth-dividing-torque", "depth-dividing reference, Slotine-Li adaptive torque",
        "nominal depth z_s", _depth_dividing(False, torque=True))
    m["depth-dividing-projected-torque"] = Method(
        "depth-dividing-projected-torque", "projected depth-dividing reference, adaptive torque",
        f"nominal depth z_s, z_min = {Z_MIN_FRACTION} min z(q0)", _depth_dividing(True, torque=True))
    m["broyden"] = Method("broyden", "uncalibrated Broyden Jacobian (Jagersand 1997), J^(0) from "
                          "the initial estimates", "measured dx", _broyden(False))
    m["broyden-true-init"] = Method("broyden-true-init", "Broyden from the true Jacobian at q(0)",
                                    "true J(q0), measured dx", _broyden(True))
    for k in PAPER_LAWS:
        m[f"{k}-ls"] = Method(f"{k}-ls", f"{k} with a least-squares reference (2N > n; "
                              "outside Theorem 1)", "-", _least_squares(k), True)
    return m


METHODS: dict[str, Method] = _registry()

#: what ``visadapt compare`` runs without ``--methods``
DEFAULT_METHODS = ("inverse-jacobian", "transpose-jacobian", "kinematic", "inverse-jacobian-frozen",
                   "kinematic-frozen", "kinematic-calibrated", "ibvs", "ibvs-true-depth",
                   "ibvs-torque", "depth-dividing", "depth-dividing-projected",
                   "depth-dividing-torque", "broyden")


def method(name: str) -> Method:
    """The method called ``name``. Raises InputError (listing the valid names)."""
    if name not in METHODS:
        raise InputError(f"unknown method '{name}'; valid: {', '.join(METHODS)}")
    return METHODS[name]


def _gain(v):
    """A gain for the settings file: a scalar, a list, or the diagonal of a diagonal matrix."""
    a = np.asarray(v, dtype=float)
    if a.ndim == 2 and np.allclose(a, np.diag(np.diag(a))):
        return {"diagonal": np.diag(a).tolist()}
    return a.tolist()


def settings(scenario, names) -> dict:
    """The shared settings and each method's a priori assumptions (written to the output)."""
    sc = scenario
    g = {law: {k: _gain(v) for k, v in sc.gains_for(law).__dict__.items()} for law in PAPER_LAWS}
    z0 = true_depths(sc)
    return {
        "scenario": sc.name, "mode": sc.mode, "duration_s": sc.duration,
        "control_period_s": sc.control_period, "integrator_step_s": sc.integrator_step,
        "n": sc.robot.nv, "feature_points": sc.robot.n_features, "m1": sc.image.m1,
        "m2": sc.image.m2, "p": sc.dynamics.p, "q0": np.asarray(sc.q0).tolist(),
        "true_depth_q0_m": z0.tolist(), "gains": g,
        "methods": {n: {"description": METHODS[n].description, "assumes": METHODS[n].assumes}
                    for n in names},
    }
