"""The paper's simulation (Sec. IV): 3-DOF elbow arm, fixed camera, gains and estimates.

Reconstruction notes: ``../shared/design/paper_3dof_model.md`` and robots/paper_3dof/README.md.
FOUND in the paper: lengths, f = 0.16 m, beta = 1200, camera axes (X_C, Y_C, Z_C) = (Y0, Z0, X0),
d_C = 6 m, gains, initial estimates, a_d, desired circle, 5 ms sampling. DERIVED: arm type,
camera at X0 = -d_C, zero principal point. PROPOSED: q(0) = [pi/3, pi/4, -pi/3], dq(0) = 0.
"""

from __future__ import annotations

import numpy as np

from ...camera.pinhole import PinholeCamera
from ...laws import Gains, Robustness
from ...laws.tuning import blend_time, per_law_gains, scaled_gains
from ...model.robot import load_robot
from ...regressors.image import ImageRegressor
from ...regressors.unknowns import camera_declared, kinematics_declared
from ...runtime.trajectories import Blend, PaperCircle
from .base import Scenario
from .paper_dynamics import PAPER_A_D_HAT0, paper_dynamic_regressor

F, BETA, D_C = 0.16, 1200.0, 6.0
F_HAT, BETA_HAT, D_C_HAT, L_HAT = 0.09, 2000.0, 3.2, 3.2
#: camera axes X_C, Y_C, Z_C along Y0, Z0, X0 (rows: camera axes in base coordinates)
R_CAMERA = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
Q0 = np.array([np.pi / 3, np.pi / 4, -np.pi / 3])
Q0_HARD = np.array([np.pi / 4, np.pi / 4, -np.pi / 2])  # |Delta x(0)| ~ 36 px


def paper_camera(f: float = F, beta: float = BETA, d_c: float = D_C) -> PinholeCamera:
    """x = f beta [X_C, Y_C] / Z_C with the camera at X0 = -d_C looking along +X0
    (focal length ``f`` [m], ``beta`` [px/m], ``d_c`` [m])."""
    return PinholeCamera(fx=f * beta, fy=f * beta, u0=0.0, v0=0.0, rotation=R_CAMERA,
                         translation=np.array([0.0, 0.0, d_c]))


def paper_image_regressor(robot, camera: PinholeCamera) -> ImageRegressor:
    """Declared structure of the paper: camera rotation known, square pixels (f beta),
    principal point zero and known, b = (0, 0, d_C) with d_C unknown; l2 (joint-3 placement)
    and l3 (tip offset) unknown. Gives a_z = [l2, l3, d_C], a_z_perp = [f_beta*l2, f_beta*l3]."""
    cam = camera_declared(camera, rotation_known=True, square_pixels=True,
                          principal_point_known=True, known_b=(0, 1))
    cam = cam.renamed({"f": "f_beta", "b3": "d_C"})
    kin = kinematics_declared(robot, {"l2": "joint3.x", "l3": "tip.x"})
    return ImageRegressor(robot, cam, kin)


def paper_scenario(q0=None, duration: float = 30.0, mode: str = "paper",
                   d_c_hat: float = D_C_HAT) -> Scenario:
    """The paper's case with all its published settings (see module docstring).

    Args:
        q0: initial joint angles [rad] (default the proposed [pi/3, pi/4, -pi/3]).
        duration: [s].
        mode: "paper" (the published laws and gains, default) or "robust" (gains scaled to
            the arm as for any arm, reference blended in from x(0), rank guard; see
            :mod:`visadapt.laws.robust`).
        d_c_hat: initial estimate of d_C [m] (the paper: 3.2; negative values test the
            central claim that the estimated depth need not stay positive).
    """
    robot = load_robot("paper_3dof")
    camera = paper_camera()
    image = paper_image_regressor(robot, camera)
    a_z, a_zperp = image.coordinates(camera)
    camera_hat = paper_camera(F_HAT, BETA_HAT, d_c_hat)
    theta_hat = image.kinematics.value(np.full(image.kinematics.size, L_HAT))  # l2^ = l3^ = 3.2
    a_z_hat0, a_zperp_hat0 = image.coordinates(camera_hat, theta_hat)
    dyn = paper_dynamic_regressor(robot.model)
    q0 = robot.configuration(Q0 if q0 is None else np.asarray(q0, dtype=float))
    trajectory, gains, robust, by_law = PaperCircle(), Gains.paper(), Robustness(), {}
    if mode == "robust":
        # robust mode: gains scaled to the arm and camera, reference blended in from x(0)

        x0 = camera.project(robot.feature_positions(q0)).ravel()
        v_typ = 2 * np.pi * 21.0 / 6.0
        gains, norms = scaled_gains(robot, image, dyn, q0, x0, a_z_hat0, a_zperp_hat0, v_typ,
                                    alpha=10.0, control_period=0.005, return_norms=True)
        robust = Robustness(y_ref_z=norms[0], y_ref_perp=norms[1])
        by_law = per_law_gains(gains, robust.normalised_transpose)
        trajectory = Blend(x0, trajectory, duration=blend_time(x0, trajectory, v_typ))
    return Scenario(
        name="paper_3dof",
        robot=robot,
        camera=camera,
        image=image,
        dynamics=dyn,
        a_z=a_z,
        a_zperp=a_zperp,
        a_d=dyn.true_parameters(robot.model),  # the URDF's: PAPER_A_D to 4 decimals
        a_z_hat0=a_z_hat0,
        a_zperp_hat0=a_zperp_hat0,
        a_d_hat0=np.array(PAPER_A_D_HAT0, dtype=float),
        trajectory=trajectory,
        q0=q0,
        dq0=np.zeros(robot.nv),
        gains=gains,
        gains_by_controller=by_law,
        camera_estimated=camera_hat,
        duration=duration,
        mode=mode,
        torque_limits=False,  # the paper applies no torque limits
        robust=robust,
    )
