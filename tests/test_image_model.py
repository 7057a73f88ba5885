"""The image model exists once: the compiled law's layout (:mod:`visadapt.laws.image_model`)
computes what the readable :mod:`visadapt.regressors.image` writes out (eqs. 6, 20, 26), on
both backends, for random configurations and estimates."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import camera_for, robot

from visadapt._numerics.jit import backend, numba_available
from visadapt.regressors import image as im
from visadapt.regressors import unknowns as P
from visadapt.regressors.image import ImageRegressor

BACKENDS = ["numpy"] + (["numba"] if numba_available() else [])


@pytest.fixture(scope="module")
def model():
    arm = robot("ur5", 3)
    cam = camera_for(arm)
    return arm, cam, ImageRegressor(arm, P.camera_generic(), P.kinematics_generic(arm))


@pytest.mark.parametrize("name", BACKENDS)
def test_the_kernel_layout_is_the_readable_image_model(model, name, rng):
    arm, cam, reg = model
    kern = backend("visadapt.laws.image_model", name)
    a_z0, a_perp0 = reg.coordinates(cam)
    for _ in range(3):
        q = arm.random_configuration(rng)
        a_z = a_z0 * (1 + 0.1 * rng.standard_normal(a_z0.shape))
        a_perp = a_perp0 * (1 + 0.1 * rng.standard_normal(a_perp0.shape))
        x, x_d = rng.uniform(100, 500, 6), rng.uniform(100, 500, 6)
        xi, dx_r = rng.standard_normal(arm.nv), rng.standard_normal(6)
        terms = reg.evaluate(q)
        A, JA, _, _ = reg.kin.fused(q)
        Ez, ez0, bz_row, bz0, Ep, ep0 = reg.law_constants().args()
        cz, cp, bz = kern.weights(Ez, ez0, bz_row, bz0, Ep, ep0, a_z, a_perp)
        assert np.allclose(A @ cz + bz, im.depth(terms, a_z), rtol=1e-12, atol=1e-12)  # eq. 6
        mid = 0.5 * (x + x_d)
        J = kern.image_jacobian(JA, cz, cp, mid)  # eq. 20
        J_ref = im.J_star(terms, x, x_d, a_z, a_perp)
        assert np.allclose(J, J_ref, rtol=1e-10, atol=1e-9 * np.abs(J_ref).max())
        Y_star, _ = kern.kinematic_regressors(A, JA, Ez, bz_row, Ep, xi, dx_r, mid)  # eq. 26
        Y_ref = im.Y_z_star(terms, xi, x + x_d, dx_r)
        assert np.allclose(Y_star, Y_ref, rtol=1e-10, atol=1e-9 * np.abs(Y_ref).max())
