"""Dynamic regressor Y_d (Slotine–Li, Property 4) and the paper's a_d coordinates."""

from __future__ import annotations

import os

import numpy as np
import pinocchio as pin
import pytest

from visadapt.errors import InputError, InvalidParameterization, NonFiniteInput, ShapeError
from visadapt.experiments.scenarios.paper_dynamics import (
    PAPER_A_D,
    PAPER_A_D_HAT0,
    paper_coordinates,
    paper_dynamic_regressor,
)
from visadapt.model.robot import load_robot
from visadapt.regressors.dynamic import DynamicRegressor, ModelNotInFamily
from visadapt.regressors.inertial import MultiDofJoint, body_names, dynamic_parameters, slotine_li_reference

TWO_LINK = os.path.join(os.path.dirname(__file__), "data", "two_link.urdf")
ROBOTS = ("paper_3dof", "panda", "ur5", "two_link")
BASE_COUNTS = {"paper_3dof": 15, "panda": 43, "ur5": 36, "two_link": 6}
L1, L2, L3 = 2.1, 2.1, 1.9
#: a_d of the URDF's physical values (the paper rounds them to 4 decimals)
A_D_URDF = np.array([8.26875, 2.9925, 1.35375, 0.2578, 10.625, 1.805, 46.305, 13.965])


@pytest.fixture(scope="module")
def robots():
    out = {name: load_robot(TWO_LINK if name == "two_link" else name) for name in ROBOTS}
    assert np.allclose(out["paper_3dof"].model.gravity.linear, [0.0, 0.0, -9.8])
    assert out["panda"].nv == 7 and out["two_link"].nq == 4 and out["two_link"].nv == 2
    return out


@pytest.fixture(scope="module")
def regs(robots):
    return {
        name: {c: DynamicRegressor(r, c) for c in ("full", "base")}
        | {"base_split": DynamicRegressor(r, "base", split_gravity=True)}
        for name, r in robots.items()
    }


@pytest.fixture(scope="module")
def paper_reg(robots):
    return paper_dynamic_regressor(robots["paper_3dof"])


def states(robot, n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield (robot.random_configuration(rng), *rng.standard_normal((3, robot.nv)))


def rel(a, b):
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300)


def coriolis_from(reg, a, q, dq):
    """C(q, dq) column by column from the regressor: C e_k = Y_d(q, dq, e_k, 0) a - g."""
    z = np.zeros(reg.nv)
    g = reg.compute(q, z, z, z) @ a
    return np.column_stack([reg.compute(q, dq, e, z) @ a - g for e in np.eye(reg.nv)])


# -- against Pinocchio ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", ROBOTS)
def test_matches_pinocchio_dynamics(name, robots, regs):
    robot = robots[name]
    m, d = robot.model, robot.model.createData()
    for q, dq, zeta, dzeta in states(robot, 5, seed=11):
        tau = (pin.crba(m, d, q) @ dzeta + pin.computeCoriolisMatrix(m, d, q, dq) @ zeta
               + pin.computeGeneralizedGravity(m, d, q))  # fmt: skip
        tau_rnea = pin.rnea(m, d, q, dq, dzeta)
        for reg in regs[name].values():
            a = reg.true_parameters()
            assert rel(reg.compute(q, dq, zeta, dzeta) @ a, tau) <= 1e-9
            assert rel(reg(q, dq, dq, dzeta) @ a, tau_rnea) <= 1e-9
            assert rel(reg.torque(q, dq, zeta, dzeta, a), tau) <= 1e-9
        Y_ref = slotine_li_reference(m, d, q, dq, zeta, dzeta)
        assert rel(regs[name]["full"].compute(q, dq, zeta, dzeta), Y_ref) <= 1e-12


@pytest.mark.parametrize("name", ROBOTS)
def test_christoffel_form_skew(name, robots, regs):
    robot, reg = robots[name], regs[name]["full"]
    m, d = robot.model, robot.model.createData()
    pi = reg.true_parameters()
    h = 1e-6
    for q, dq, _, _ in states(robot, 3, seed=5):
        C = coriolis_from(reg, pi, q, dq)
        assert rel(C, pin.computeCoriolisMatrix(m, d, q, dq)) <= 1e-9
        Mp = pin.crba(m, d, pin.integrate(m, q, h * dq)).copy()
        Mm = pin.crba(m, d, pin.integrate(m, q, -h * dq)).copy()
        N = (Mp - Mm) / (2 * h) - 2 * C
        assert np.abs(N + N.T).max() <= 1e-6 * max(1.0, np.abs(C).max())


def test_split_gravity_parts(robots):
    robot = robots["ur5"]
    m, d = robot.model, robot.model.createData()
    reg = DynamicRegressor(robot, "full", split_gravity=True)
    n10 = 10 * (m.njoints - 1)
    pi = dynamic_parameters(m)
    assert np.array_equal(reg.true_parameters(), np.concatenate([pi, pi]))
    assert reg.names[n10].endswith("[g]") and not reg.names[n10 - 1].endswith("[g]")
    for q, dq, zeta, dzeta in states(robot, 3, seed=2):
        Y = reg.compute(q, dq, zeta, dzeta)
        g = pin.computeGeneralizedGravity(m, d, q)
        inertial = pin.crba(m, d, q) @ dzeta + pin.computeCoriolisMatrix(m, d, q, dq) @ zeta
        assert rel(Y[:, n10:] @ pi, g) <= 1e-9
        assert rel(Y[:, :n10] @ pi, inertial) <= 1e-9


# -- base parameters ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ROBOTS)
def test_base_reproduces_full(name, robots, regs):
    robot, full, base = robots[name], regs[name]["full"], regs[name]["base"]
    assert base.p == BASE_COUNTS[name] == len(base.names) == base.base_map.shape[0]
    rng = np.random.default_rng(3)
    pis = [full.true_parameters(), rng.standard_normal(full.n_full)]
    rows_full, rows_base = [], []
    for st in states(robot, 12, seed=99):  # not the identification samples
        rows_full.append(full.compute(*st))
        rows_base.append(base.compute(*st))
    S_full, S_base = np.vstack(rows_full), np.vstack(rows_base)
    for pi in pis:
        assert rel(S_base @ (base.base_map @ pi), S_full @ pi) <= 1e-9
    # the base count is the rank of the full regressor, and the kept columns are full rank
    sv = np.linalg.svd(S_full, compute_uv=False)
    assert int(np.sum(sv > 1e-9 * sv[0])) == base.p
    assert np.linalg.matrix_rank(S_base) == base.p
    assert base.true_parameters().shape == (base.p,)


def test_base_names_read_well(regs):
    panda, ur5 = regs["panda"]["base"], regs["ur5"]["base"]
    assert panda.names[0] == "panda_link1.Izz" and "panda_link3.Izz" in panda.names
    assert not any(n.endswith(".m") for n in panda.names)  # masses fold into the parents
    assert "upper_arm_link.Iyy" in ur5.names  # UR5 shoulder lift turns about y
    expr = regs["two_link"]["base"].base_expressions()
    assert expr[0] == "upper.Iyy + 0.36 fore.m" and expr[1] == "upper.mx + 0.6 fore.m"
    assert regs["two_link"]["full"].base_expressions() == regs["two_link"]["full"].names
    assert body_names(load_robot(TWO_LINK)) == ("upper", "fore")
    split = regs["two_link"]["base_split"]
    assert "upper.mx[g]" in split.names and "upper.mx" not in split.names
    assert "DynamicRegressor(base" in repr(split)


def test_out_buffer_and_call(robots, regs):
    robot = robots["panda"]
    q, dq, zeta, dzeta = next(states(robot, 1, seed=4))
    for reg in regs["panda"].values():
        Y = reg.compute(q, dq, zeta, dzeta)
        out = np.full((reg.nv, reg.p), np.nan)
        assert reg.compute(q, dq, zeta, dzeta, out=out) is out
        assert np.array_equal(out, Y) and np.array_equal(reg(q, dq, zeta, dzeta), Y)
        assert reg.compute(q, dq, zeta, dzeta) is not Y  # results are not overwritten
        Y0, tau0 = reg.compute_with_offset(q, dq, zeta, dzeta)
        assert np.array_equal(Y0, Y) and not reg.has_offset and not tau0.any()
        strided = np.empty((reg.p, reg.nv)).T  # right shape, not C-contiguous: fine
        assert np.array_equal(reg.compute(q, dq, zeta, dzeta, out=strided), Y)
        with pytest.raises(ShapeError):
            reg.compute(q, dq, zeta, dzeta, out=np.empty((reg.p, reg.nv)))


# -- user coordinates -----------------------------------------------------------------------------


def test_user_coordinates_with_offset(robots):
    robot = robots["two_link"]
    m, d = robot.model, robot.model.createData()
    pi = dynamic_parameters(m)
    j_izz, j_m = 10 + 6, 10 + 0  # fore.Iyy (axis inertia) and fore.m
    T = np.zeros((20, 2))
    T[j_izz, 0] = 1.0
    T[j_m, 1] = 1.0
    pi0 = pi.copy()
    pi0[[j_izz, j_m]] = 0.0
    reg = DynamicRegressor(robot, T=T, pi0=pi0, names=["Iyy2", "m2"])
    assert reg.coordinates == "user" and reg.has_offset and reg.names == ("Iyy2", "m2")
    a = reg.true_parameters()
    assert np.allclose(a, pi[[j_izz, j_m]], rtol=1e-10)
    for q, dq, zeta, dzeta in states(robot, 3, seed=8):
        tau = (pin.crba(m, d, q) @ dzeta + pin.computeCoriolisMatrix(m, d, q, dq) @ zeta
               + pin.computeGeneralizedGravity(m, d, q))  # fmt: skip
        Y, tau0 = reg.compute_with_offset(q, dq, zeta, dzeta)
        assert rel(Y @ a + tau0, tau) <= 1e-9
        assert rel(reg.torque(q, dq, zeta, dzeta, a), tau) <= 1e-9
    assert DynamicRegressor(robot, T=T).names == ("a1", "a2")


# -- the paper arm --------------------------------------------------------------------------------


def paper_closed_form(a, q, dq, zeta, dzeta):
    """M dzeta + C zeta + g of paper_3dof_model.md §6, written out by hand."""
    a1, a2, a3, a4, a5, a6, a7, a8 = a
    _, q2, q3 = q
    u1, u2, u3 = dq
    c2, c3, s3 = np.cos(q2), np.cos(q3), np.sin(q3)
    c23, s23 = np.cos(q2 + q3), np.sin(q2 + q3)
    M = np.array([
        [a1 * c2**2 + 2 * a2 * c2 * c23 + a3 * c23**2 + a4, 0.0, 0.0],
        [0.0, a5 + 2 * a2 * c3, a6 + a2 * c3],
        [0.0, a6 + a2 * c3, a6],
    ])  # fmt: skip
    e12 = a1 * np.sin(2 * q2) + 2 * a2 * np.sin(2 * q2 + q3) + a3 * np.sin(2 * q2 + 2 * q3)
    e13 = 2 * a2 * s23 * c2 + a3 * np.sin(2 * q2 + 2 * q3)
    C = np.array([
        [-0.5 * u2 * e12 - 0.5 * u3 * e13, -0.5 * u1 * e12, -0.5 * u1 * e13],
        [0.5 * u1 * e12, -a2 * u3 * s3, -a2 * (u2 + u3) * s3],
        [0.5 * u1 * e13, a2 * u2 * s3, 0.0],
    ])  # fmt: skip
    g = np.array([0.0, a7 * c2 + a8 * c23, a8 * c23])
    return M @ dzeta + C @ zeta + g


def test_paper_regressor_matches_closed_form(robots, paper_reg):
    assert paper_reg.p == 8 and paper_reg.names == tuple(f"a{i}" for i in range(1, 9))
    assert paper_reg.split_gravity and not paper_reg.has_offset
    m, d = robots["paper_3dof"].model, robots["paper_3dof"].model.createData()
    for q, dq, zeta, dzeta in states(robots["paper_3dof"], 6, seed=21):
        Y = paper_reg.compute(q, dq, zeta, dzeta)
        # column by column: Y[:, i] is the closed form with a = e_i
        Y_closed = np.column_stack([paper_closed_form(e, q, dq, zeta, dzeta) for e in np.eye(8)])
        assert np.abs(Y - Y_closed).max() <= 1e-12 * max(1.0, np.abs(Y_closed).max())
        tau = paper_closed_form(PAPER_A_D, q, dq, zeta, dzeta)
        assert rel(Y @ np.array(PAPER_A_D), tau) <= 1e-12
        # the URDF's own dynamics are the closed form with its unrounded a_d
        tau_urdf = (pin.crba(m, d, q) @ dzeta + pin.computeCoriolisMatrix(m, d, q, dq) @ zeta
                    + pin.computeGeneralizedGravity(m, d, q))  # fmt: skip
        assert rel(tau_urdf, paper_closed_form(A_D_URDF, q, dq, zeta, dzeta)) <= 1e-12


def test_paper_true_coordinates(paper_reg):
    a = paper_reg.true_parameters()
    assert np.allclose(a, A_D_URDF, rtol=0, atol=1e-10)
    assert np.abs(a - np.array(PAPER_A_D)).max() <= 1e-4  # the paper rounds to 4 decimals
    assert PAPER_A_D_HAT0 == (0, 0, 0, 0, 0, 0, 30, 0)


def test_paper_fk(robots):
    robot = robots["paper_3dof"]
    assert robot.ee_frame == "tip"
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 3)
        c1, s1, c2, s2 = np.cos(q[0]), np.sin(q[0]), np.cos(q[1]), np.sin(q[1])
        c23, s23 = np.cos(q[1] + q[2]), np.sin(q[1] + q[2])
        rho = L2 * c2 + L3 * c23
        r = np.array([c1 * rho, s1 * rho, L1 + L2 * s2 + L3 * s23])
        assert np.allclose(robot.feature_positions(q)[0], r, rtol=0, atol=1e-12)


def test_paper_urdf_file():
    from visadapt.model.catalog import PAPER_3DOF_URDF

    link = PAPER_3DOF_URDF
    assert os.path.islink(link) and not os.path.isabs(os.readlink(link))
    target = os.path.realpath(link)
    assert target.endswith(os.path.join("robots", "paper_3dof", "paper_3dof.urdf"))
    m = pin.buildModelFromUrdf(link)
    assert [m.names[j] for j in (1, 2, 3)] == ["joint1", "joint2", "joint3"]
    assert np.allclose(m.velocityLimit, 10) and np.allclose(m.effortLimit, 2000)
    assert np.allclose(m.upperPositionLimit, np.pi) and np.allclose(m.lowerPositionLimit, -np.pi)
    geom = pin.buildGeomFromUrdf(m, link, pin.GeometryType.VISUAL)
    assert geom.ngeoms >= 4


# -- errors ---------------------------------------------------------------------------------------


def test_input_errors(robots, regs):
    reg = regs["two_link"]["base"]
    robot = robots["two_link"]
    q, dq, zeta, dzeta = next(states(robot, 1, seed=1))
    with pytest.raises(ShapeError):
        reg.compute(np.zeros(2), dq, zeta, dzeta)  # nq = 4 != nv = 2
    with pytest.raises(ShapeError):
        reg.compute(q, dq, zeta, np.zeros((2, 1)))
    with pytest.raises(ShapeError):
        reg.torque(q, dq, zeta, dzeta, np.zeros(reg.p + 1))
    bad = dzeta.copy()
    bad[1] = np.nan
    with pytest.raises(NonFiniteInput) as info:
        reg.compute(q, dq, zeta, bad)
    assert info.value.name == "dzeta"
    q_inf = q.copy()
    q_inf[0] = np.inf
    with pytest.raises(NonFiniteInput) as info:
        reg.compute(q_inf, dq, zeta, dzeta)
    assert info.value.name == "q"
    with pytest.raises(NonFiniteInput) as info:  # finite inputs whose torques overflow
        reg.compute(q, 1e200 * np.ones(2), zeta, dzeta)
    assert "too large" in str(info.value)
    with pytest.raises(InputError):
        DynamicRegressor("panda")


def test_multi_dof_joints_rejected():
    """With a spherical joint the polarised C is not a Christoffel form (checked: Mdot - 2C
    is not skew), so such models are refused."""
    m = pin.Model()
    j1 = m.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "j1")
    m.appendBodyToJoint(j1, pin.Inertia.Random(), pin.SE3.Identity())
    j2 = m.addJoint(j1, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    m.appendBodyToJoint(j2, pin.Inertia.Random(), pin.SE3.Identity())
    with pytest.raises(MultiDofJoint) as info:
        DynamicRegressor(m)
    assert info.value.joint == "ball" and info.value.nv == 3


def test_invalid_parameterizations(robots):
    robot = robots["two_link"]
    with pytest.raises(InvalidParameterization):
        DynamicRegressor(robot, "minimal")
    with pytest.raises(InvalidParameterization):
        DynamicRegressor(robot, "base", T=np.eye(20)[:, :2])
    with pytest.raises(InvalidParameterization):
        DynamicRegressor(robot, T=np.eye(20)[:, :2], names=["only one"])
    with pytest.raises(InvalidParameterization):
        DynamicRegressor(robot, n_samples=0)
    with pytest.raises(ShapeError):
        DynamicRegressor(robot, T=np.eye(19)[:, :2])
    with pytest.raises(ShapeError):
        DynamicRegressor(robot, T=np.eye(20)[:, :2], pi0=np.zeros(19))
    T_nan = np.eye(20)[:, :2]
    T_nan[0, 0] = np.nan
    with pytest.raises(NonFiniteInput):
        DynamicRegressor(robot, T=T_nan)
    with pytest.raises(InvalidParameterization, match="not independent"):  # upper.m never acts
        DynamicRegressor(robot, T=np.eye(20)[:, [6, 0]])
    with pytest.raises(InvalidParameterization):  # another robot's inertias
        DynamicRegressor(robot, "base").true_parameters(robots["paper_3dof"])


def test_paper_needs_split_gravity(robots):
    """Without the gravity copy, a2 (l2 mx3 in M, C) and a8 (g mx3 in g) are one parameter."""
    m = robots["paper_3dof"].model
    T = paper_coordinates(m)
    n = T.shape[0] // 2
    with pytest.raises(InvalidParameterization, match="split_gravity"):
        DynamicRegressor(m, T=T[:n] + T[n:])


def test_paper_model_not_in_family(robots, paper_reg):
    m = robots["paper_3dof"].model.copy()
    I2 = m.inertias[2]
    m.inertias[2] = pin.Inertia(I2.mass, I2.lever + np.array([0.0, 0.1, 0.0]), I2.inertia)
    with pytest.raises(ModelNotInFamily) as info:
        paper_reg.true_parameters(m)
    assert info.value.residual > info.value.tolerance
    assert isinstance(info.value, InvalidParameterization)


def test_paper_structure_checks(robots):
    with pytest.raises(InvalidParameterization):
        paper_dynamic_regressor(robots["panda"])
    base = robots["paper_3dof"].model

    def variant(edit):
        m = base.copy()
        edit(m)
        return m

    def shift_joint3(m):
        m.jointPlacements[3] = pin.SE3(np.eye(3), np.array([2.1, 0.1, 0.0]))

    def shift_joint2(m):
        m.jointPlacements[2] = pin.SE3(m.jointPlacements[2].rotation, np.array([0.2, 0, 2.1]))

    def no_gravity(m):
        m.gravity.linear = np.zeros(3)

    for edit in (shift_joint3, shift_joint2, no_gravity):
        with pytest.raises(InvalidParameterization, match="paper's 3-DOF"):
            paper_dynamic_regressor(variant(edit))
