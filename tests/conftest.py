"""Shared fixtures: real arms (example-robot-data), the paper arm, and cameras looking at them."""

from __future__ import annotations

import functools
import os

import numpy as np
import pytest

from visadapt.camera.pinhole import PinholeCamera
from visadapt.model.robot import load_robot

# MuJoCo's headless OpenGL, whichever test imports mujoco first (rendered scenes need it)
os.environ.setdefault("MUJOCO_GL", "egl")


@functools.cache
def robot(name: str, n_features: int = 1):
    """Cached robots: 'paper_3dof', 'panda', 'ur5', 'two_dof' (example-robot-data asr_twodof),
    with 1 or 3 feature points on the end effector."""
    source = "asr_twodof" if name == "two_dof" else name
    r = load_robot(source)
    if n_features == 3:
        r = r.with_features([[0.0, 0.0, 0.0], [0.05, 0.0, 0.02], [0.0, 0.04, 0.06]])
    return r


def camera_for(r) -> PinholeCamera:
    """A camera about 1.5 m (scaled to the arm's reach) away, looking at the arm."""
    if r.name == "paper_3dof":
        from visadapt.experiments.scenarios.paper import paper_camera

        return paper_camera()
    reach = float(np.sum([np.linalg.norm(r.model.jointPlacements[j].translation) for j in r.chain]))
    reach = max(reach, 0.2)
    return PinholeCamera.look_at([1.8 * reach + 0.5, 0.3 * reach, 0.6 * reach],
                                 [0.0, 0.0, 0.3 * reach], fx=820.0, fy=780.0)


ARMS = [("paper_3dof", 1), ("panda", 1), ("panda", 3), ("ur5", 1), ("two_dof", 1)]


@pytest.fixture(params=ARMS, ids=lambda p: f"{p[0]}-{p[1]}pt")
def arm(request):
    return robot(*request.param)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def step_inputs(q, dq, x, dx, target) -> dict:
    """Keyword arguments of ``Controller.step`` (target: ``(x_d, dx_d, ddx_d)``)."""
    x_d, dx_d, ddx_d = target
    return {"q": q, "dq": dq, "x": x, "dx": dx, "x_d": x_d, "dx_d": dx_d, "ddx_d": ddx_d}


def user_offset_dynamics(r):
    """User dynamic coordinates with a known offset: pi = T a + pi0, T the identity columns of
    the base set's kept parameters, pi0 the model's other parameters (nonzero).

    Returns ``(DynamicRegressor, true a)``."""
    from visadapt.regressors.dynamic import DynamicRegressor
    from visadapt.regressors.inertial import dynamic_parameters

    base = DynamicRegressor(r.model)
    pi = dynamic_parameters(r.model)
    T = np.zeros((pi.size, base.p))
    T[base.kept, np.arange(base.p)] = 1.0
    pi0 = pi.copy()
    pi0[base.kept] = 0.0
    dyn = DynamicRegressor(r.model, coordinates="user", T=T, pi0=pi0)
    assert dyn.has_offset and np.abs(pi0).max() > 0
    return dyn, pi[base.kept].copy()
