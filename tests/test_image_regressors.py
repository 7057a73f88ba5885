"""Property 1 (eqs. 5-10, 20, 26): the camera x kinematics regressors against independent truth.

Truth is computed without the regressors: Pinocchio forward kinematics of a copy of the model
whose joint placements carry the (true or estimated) translations, the camera matrix H, frame
Jacobians, and central finite differences.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import camera_for, robot

from visadapt.errors import InvalidParameterization
from visadapt.regressors import image as im
from visadapt.regressors import unknowns as P
from visadapt.regressors.image import ImageRegressor

RTOL = 1e-9


def rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.abs(a - b).max() / max(1.0, np.abs(b).max())


def structures(r, cam):
    """(name, camera parameterisation, kinematic parameterisation) to test on this arm."""
    out = [("generic", P.camera_generic(), P.kinematics_generic(r))]
    out.append(("declared", P.camera_declared(cam, rotation_known=True),
                P.kinematics_declared(r, [r.model.names[r.chain[-1]]])))
    out.append(("known-kinematics", P.camera_declared(cam, rotation_known=False),
                P.kinematics_known(r)))
    return out


def points_with(r, theta, q):
    """World positions of the features for translations theta, by Pinocchio FK on a copy."""
    model = r.model.copy()
    blocks = P.translation_blocks(r)
    for j, vec in zip(r.chain, theta[: len(r.chain)], strict=True):
        model.jointPlacements[j] = pin.SE3(model.jointPlacements[j].rotation, vec)
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    oMi = data.oMi[r.ee_joint]
    del blocks
    return oMi.translation + theta[len(r.chain):] @ oMi.rotation.T


def perturb(par: P.AffineParameterization, value, rng, scale=0.2):
    """Random point of the parameterisation near ``value``."""
    p = par.coordinates(value)
    return par.value(p * (1 + scale * rng.standard_normal(p.shape)) + 0.01 * rng.standard_normal(p.shape))


@pytest.fixture(params=["generic", "declared", "known-kinematics"])
def setup(arm, request):
    cam = camera_for(arm)
    name, cp, kp = {s[0]: s for s in structures(arm, cam)}[request.param]
    return arm, cam, ImageRegressor(arm, cp, kp)


def test_depth_and_projection_identities(setup, rng):
    """z phi = z0 phi + Y_z a_z, for the true values and for random estimates (eq. 7)."""
    r, cam, reg = setup
    theta = P.robot_translations(r)
    for trial in range(4):
        q = r.random_configuration(rng)
        if trial == 0:
            H, th = cam.H, theta
        else:
            H = perturb(reg.camera, cam.H, rng)
            th = perturb(reg.kinematics, theta, rng)
        a_z, a_perp = reg.coordinates(H, th)
        pts = points_with(r, th, q)
        z_true = pts @ H[2, :3] + H[2, 3]
        terms = reg.evaluate(q)
        assert rel(im.depth(terms, a_z), z_true) < RTOL
        phi = rng.standard_normal(2 * r.n_features)
        lhs = np.repeat(terms.z0, 2) * phi + im.Y_z(terms, phi) @ a_z
        assert rel(lhs, np.repeat(z_true, 2) * phi) < RTOL


def test_velocity_regressors_against_frame_jacobian(setup, rng):
    """J_perp xi = Dbar J_r xi (eq. 10) and (J_z xi) phi = Ybar a_z + known (eqs. 8-9)."""
    r, cam, reg = setup
    model, data = r.model, r.model.createData()
    a_z, a_perp = reg.coordinates(cam)
    D = cam.D
    for _ in range(4):
        q = r.random_configuration(rng)
        xi = rng.standard_normal(r.nv)
        phi = rng.standard_normal(2 * r.n_features)
        terms = reg.evaluate(q)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J6 = pin.getFrameJacobian(model, data, r.frame_id, pin.LOCAL_WORLD_ALIGNED)
        R = data.oMf[r.frame_id].rotation
        for k, c in enumerate(r.features):
            rdot = J6[:3] @ xi + np.cross(J6[3:] @ xi, R @ c)
            assert rel(im.J_perp(terms, a_perp)[k] @ xi, D[:2] @ rdot) < RTOL
            assert rel(im.J_z(terms, a_z)[k] @ xi, D[2] @ rdot) < RTOL
        Yp = im.Y_z_perp(terms, xi)
        assert rel(Yp @ a_perp + (terms.Jp0 @ xi).ravel(), (im.J_perp(terms, a_perp) @ xi).ravel()) < RTOL
        zdot = im.J_z(terms, a_z) @ xi
        Yb = im.Y_z_bar(terms, xi, phi)
        assert rel(Yb @ a_z + np.repeat(terms.Jz0 @ xi, 2) * phi, np.repeat(zdot, 2) * phi) < RTOL
        # eq. 26: Y_z* = Y_z(psi) + 1/2 Ybar(xi, phi)
        psi = rng.standard_normal(2 * r.n_features)
        assert rel(im.Y_z_star(terms, xi, phi, psi), im.Y_z(terms, psi) + 0.5 * Yb) < RTOL


def test_image_velocity_eq4_against_finite_differences(setup, rng):
    """dx = (1/z) (J_perp - x J_z) dq (eqs. 4-5) and dz = J_z dq (eq. 6), central differences."""
    r, cam, reg = setup
    a_z, a_perp = reg.coordinates(cam)
    h = 1e-6
    for _ in range(3):
        q = r.random_configuration(rng)
        dq = rng.standard_normal(r.nv)
        x = cam.project(r.feature_positions(q)).ravel()
        qp, qm = pin.integrate(r.model, q, h * dq), pin.integrate(r.model, q, -h * dq)
        fd_x = (cam.project(r.feature_positions(qp)) - cam.project(r.feature_positions(qm))).ravel() / (2 * h)
        fd_z = (cam.depth(r.feature_positions(qp)) - cam.depth(r.feature_positions(qm))) / (2 * h)
        terms = reg.evaluate(q)
        assert rel(im.image_jacobian(terms, x, a_z, a_perp) @ dq, fd_x) < 1e-7
        assert rel(im.J_z(terms, a_z) @ dq, fd_z) < 1e-7


def test_time_derivatives_with_estimate_rates(setup, rng):
    """d/dt J*^ and d/dt z_hat (needed by eq. 23) against central differences along
    (q + h dq, a_hat + h da_hat, x + h dx, x_d + h dx_d)."""
    r, cam, reg = setup
    a_z, a_perp = reg.coordinates(cam)
    n2 = 2 * r.n_features
    h = 1e-6
    for _ in range(3):
        q = r.random_configuration(rng)
        dq = rng.standard_normal(r.nv)
        az = a_z * (1 + 0.3 * rng.standard_normal(a_z.shape))
        ap = a_perp * (1 + 0.3 * rng.standard_normal(a_perp.shape))
        daz, dap = rng.standard_normal(a_z.shape), rng.standard_normal(a_perp.shape)
        x, dx = 100 * rng.standard_normal(n2), 50 * rng.standard_normal(n2)
        xd, dxd = 100 * rng.standard_normal(n2), 50 * rng.standard_normal(n2)
        terms = reg.evaluate(q, dq)
        dJ = im.J_star_rate(terms, x, xd, dx, dxd, az, ap, daz, dap)
        dz = im.depth_rate(terms, dq, az, daz)

        def at(sign):
            tq = reg.evaluate(pin.integrate(r.model, q, sign * h * dq))
            J = im.J_star(tq, x + sign * h * dx, xd + sign * h * dxd, az + sign * h * daz, ap + sign * h * dap)
            return J, im.depth(tq, az + sign * h * daz)

        (Jp, zp), (Jm, zm) = at(1), at(-1)
        assert rel(dJ, (Jp - Jm) / (2 * h)) < 1e-7
        assert rel(dz, (zp - zm) / (2 * h)) < 1e-7
        # the estimate-rate part on its own: J* is affine in the parameters
        part = im.J_star_rate_from_estimates(terms, x, xd, daz, dap)
        assert rel(part, im.J_star(terms, x, xd, daz, dap) - _known(terms, x, xd)) < RTOL


def _known(terms, x, xd):
    """The known (parameter-free) part of J*: J* evaluated at zero parameters."""
    return im.J_star(terms, x, xd, np.zeros(terms.cz.shape[1]), np.zeros(terms.JpY.shape[3]))


def test_J_star_definition_eq20(setup, rng):
    r, cam, reg = setup
    a_z, a_perp = reg.coordinates(cam)
    q = r.random_configuration(rng)
    terms = reg.evaluate(q)
    x, xd = rng.standard_normal((2, 2 * r.n_features)) * 80
    Jp, Jz = im.J_perp(terms, a_perp), im.J_z(terms, a_z)
    expect = np.vstack([Jp[k] - 0.5 * np.outer(x[2 * k:2 * k + 2] + xd[2 * k:2 * k + 2], Jz[k])
                        for k in range(r.n_features)])
    assert rel(im.J_star(terms, x, xd, a_z, a_perp), expect) < RTOL


# -- dimensions ---------------------------------------------------------------------------------


def test_paper_structure_comes_out_of_the_generic_machinery():
    from visadapt.experiments.scenarios.paper import paper_camera, paper_image_regressor

    r = robot("paper_3dof")
    reg = paper_image_regressor(r, paper_camera())
    assert reg.names_z == ("l2", "l3", "d_C")
    assert reg.names_perp == ("f_beta*l2", "f_beta*l3")
    a_z, a_perp = reg.coordinates(paper_camera())
    np.testing.assert_allclose(a_z, [2.1, 1.9, 6.0], rtol=1e-12)
    np.testing.assert_allclose(a_perp, [403.2, 364.8], rtol=1e-12)
    # the paper's initial estimates: l2^ = l3^ = d_C^ = 3.2, f^ beta^ = 0.09 * 2000
    a_z0, a_p0 = reg.coordinates(paper_camera(0.09, 2000.0, 3.2), reg.kinematics.value([3.2, 3.2]))
    np.testing.assert_allclose(a_z0, [3.2, 3.2, 3.2], rtol=1e-12)
    np.testing.assert_allclose(a_p0, [576.0, 576.0], rtol=1e-12)
    # with l1 also declared unknown it drops out (joint 1 turns about the axis l1 lies on)
    kin = P.kinematics_declared(r, {"l1": "joint2.z", "l2": "joint3.x", "l3": "tip.x"})
    reg2 = ImageRegressor(r, reg.camera, kin)
    assert reg2.names_z == ("l2", "l3", "d_C") and reg2.names_perp == ("f_beta*l2", "f_beta*l3")


def test_paper_regressors_match_closed_form(rng):
    """Against the closed forms of paper_3dof_model.md §3 (w, Z1, Z2, B1, B2)."""
    from visadapt.experiments.scenarios.paper import paper_camera, paper_image_regressor

    r = robot("paper_3dof")
    reg = paper_image_regressor(r, paper_camera())
    for _ in range(3):
        q = rng.uniform(-np.pi, np.pi, 3)
        xi, phi = rng.standard_normal(3), rng.standard_normal(2)
        c1, s1, c2, s2 = np.cos(q[0]), np.sin(q[0]), np.cos(q[1]), np.sin(q[1])
        c23, s23 = np.cos(q[1] + q[2]), np.sin(q[1] + q[2])
        w = np.array([c1 * c2, c1 * c23, 1.0])
        Z1 = np.array([-s1 * c2, -c1 * s2, 0.0])
        Z2 = np.array([-s1 * c23, -c1 * s23, -c1 * s23])
        B1 = np.array([[c1 * c2, -s1 * s2, 0], [0, c2, 0]])
        B2 = np.array([[c1 * c23, -s1 * s23, -s1 * s23], [0, c23, c23]])
        terms = reg.evaluate(q)
        assert rel(im.Y_z(terms, phi), np.outer(phi, w)) < RTOL
        assert rel(im.Y_z_bar(terms, xi, phi), np.outer(phi, [Z1 @ xi, Z2 @ xi, 0])) < RTOL
        assert rel(im.Y_z_perp(terms, xi), np.column_stack([B1 @ xi, B2 @ xi])) < RTOL


def test_panda_generic_dimensions():
    r = robot("panda")
    reg = ImageRegressor(r, P.camera_generic(), P.kinematics_generic(r))
    assert (reg.m1, reg.m2) == (19, 36)  # adaptation_notes.md: 19 and 36 base
    assert reg.names_z[0] == "H[2,3]"  # b3 is kept; the constant product folds into it


def test_multiple_points_share_parameters(rng):
    r = robot("panda", 3)
    cam = camera_for(r)
    reg = ImageRegressor(r, P.camera_declared(cam), P.kinematics_known(r))
    q = r.random_configuration(rng)
    terms = reg.evaluate(q)
    a_z, a_perp = reg.coordinates(cam)
    assert terms.cz.shape == (3, reg.m1) and im.J_star(terms, np.zeros(6), np.zeros(6), a_z, a_perp).shape == (6, 7)
    np.testing.assert_allclose(im.depth(terms, a_z), cam.depth(r.feature_positions(q)), rtol=1e-12)


# -- errors -------------------------------------------------------------------------------------


def test_errors():
    r = robot("paper_3dof")
    from visadapt.experiments.scenarios.paper import paper_camera

    cam = paper_camera()
    par = P.camera_declared(cam, rotation_known=True)
    other = cam.__class__(fx=190, fy=190, rotation=np.eye(3), translation=[0, 0, 6])
    with pytest.raises(InvalidParameterization, match="not representable"):
        par.coordinates(other.H, "camera matrix H")
    with pytest.raises(InvalidParameterization, match="no translation block named 'nope'"):
        P.kinematics_declared(r, ["nope.x"])
    with pytest.raises(InvalidParameterization, match="single entry"):
        P.kinematics_declared(robot("panda"), {"a": "panda_joint5"})  # has x and y
    with pytest.raises(InvalidParameterization, match="square_pixels"):
        P.camera_declared(cam.__class__(fx=100, fy=120), square_pixels=True)
    with pytest.raises(InvalidParameterization, match="cannot rename"):
        par.renamed({"zz": "a"})
    with pytest.raises(InvalidParameterization, match="duplicate"):
        P.AffineParameterization(("a", "a"), np.zeros(2), np.zeros((2, 2)))
    with pytest.raises(InvalidParameterization, match="expected 2 values"):
        P.kinematics_declared(r, ["joint3.x", "tip.x"]).value([1.0])
    with pytest.raises(InvalidParameterization, match="parameterisation must be of"):
        ImageRegressor(r, P.kinematics_known(r), P.kinematics_known(r))
    with pytest.raises(InvalidParameterization, match="kinematic parameterisation"):
        ImageRegressor(r, par, par)
    terms = ImageRegressor(r, par, P.kinematics_known(r)).evaluate(np.zeros(3))
    with pytest.raises(InvalidParameterization, match="needs terms evaluated with dq"):
        im.J_star_rate(terms, np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(terms.cz.shape[1]),
                       np.zeros(terms.JpY.shape[3]), np.zeros(terms.cz.shape[1]), np.zeros(terms.JpY.shape[3]))
