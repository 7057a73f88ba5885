"""The reference of every scenario-file key, and the generator of ``docs/scenario.md``.

:data:`KEYS` documents each key of :data:`visadapt.experiments.scenarios.config.SCHEMA` (and of
:data:`~visadapt.experiments.scenarios.config.GAIN_KEYS`): its type, default and meaning with units.
``tests/test_docs.py`` checks that both name the same keys and that ``docs/scenario.md`` is
the current output of::

    python -m visadapt.experiments.scenarios.reference docs/scenario.md
"""

from __future__ import annotations

import sys

__all__ = ["KEYS", "markdown", "main"]

#: section -> {key: (type, default, meaning with units)}; "controller.gains" holds the gain
#: overrides.
KEYS: dict[str, dict[str, tuple[str, str, str]]] = {
    "robot": {
        "name": ("string", "—", "example-robot-data name (`panda`, `ur5`, ...) or `paper_3dof`; "
                 "give exactly one of `name` and `urdf`"),
        "urdf": ("string", "—", "path to a URDF, relative to the scenario file"),
        "ee_frame": ("string", "the arm's known tool frame, else the last frame of the chain",
                     "frame carrying the feature points (printed by `visadapt run`)"),
        "lock": ("list of strings", "the grippers of panda and z1, nothing otherwise",
                 "joints locked at their neutral position"),
        "features": ("list of [x, y, z]", "[[0, 0, 0]] (the frame's origin; `visadapt run "
                     "--robot` uses [[0, 0, 0.1]])",
                     "feature points in the end-effector frame [m], one image point each (at "
                     "least one: `[]` is refused)"),
        "q0": ("list of numbers", "the arm's home configuration",
               "initial joint angles [rad] (prismatic joints [m]), one per DOF"),
        "package_dirs": ("list of strings", "[]", "folders searched for `package://` meshes"),
    },
    "camera": {
        "eye": ("[x, y, z]", "placed at 1.2 x the arm's reach", "camera centre in the world [m]"),
        "target": ("[x, y, z]", "the feature points at q0", "point the optical axis goes "
                   "through [m] (with `eye`)"),
        "up": ("[x, y, z]", "[0, 0, 1]", "world direction that appears up in the image (with `eye`)"),
        "fx": ("number", "800", "focal length [px]"),
        "fy": ("number", "fx", "focal length along v [px]"),
        "u0": ("number", "width / 2", "principal point u [px]"),
        "v0": ("number", "height / 2", "principal point v [px]"),
        "skew": ("number", "0", "pixel skew [px]"),
        "width": ("number", "640", "image width [px]"),
        "height": ("number", "480", "image height [px]"),
        "rotation": ("3x3 list", "identity", "world-to-camera rotation (instead of `eye`)"),
        "translation": ("[x, y, z]", "[0, 0, 0]", "world-to-camera translation [m] (with `rotation`)"),
        "distance": ("number", "1.2 x the arm's reach", "distance of the automatic camera [m] "
                     "(neither `eye` nor `rotation` given)"),
    },
    "unknowns": {
        "camera": ("`generic` or `declared`", "generic",
                   "generic: all 12 entries of H = [D b] unknown; declared: the flags below"),
        "kinematics": ("`generic`, `known` or a list", "generic",
                       "which URDF translations are unknown: all nonzero ones, none, or a list "
                       "like [\"joint3.x\", \"panda_hand\"]"),
        "rotation_known": ("bool", "true", "declared camera: the rotation is known"),
        "square_pixels": ("bool", "false", "declared camera: fx = fy"),
        "principal_point_known": ("bool", "false", "declared camera: u0, v0 known"),
        "skew_known": ("bool", "true", "declared camera: the skew is known"),
        "known_b": ("list of integers", "[]", "declared camera: indices of known entries of b"),
        "dynamics": ("`base` or `full`", "base", "the torque laws' dynamic unknowns: the base "
                     "parameters, or ten per body (`<body>.m, .mx, .my, .mz, .Ixx, .Ixy, .Iyy, "
                     ".Ixz, .Iyz, .Izz`), which robust mode keeps physically consistent "
                     "(docs/robust.md)"),
    },
    "estimates": {
        "seed": ("integer", "0", "seed of the wrong initial estimates"),
        "intrinsics_error": ("number", "0.2", "relative error of the initial intrinsics (fraction)"),
        "position_error": ("number", "0.05", "error of the initial camera position [m]"),
        "angle_error_deg": ("number", "5", "error of the initial camera orientation [deg]"),
        "translation_error": ("number", "0.1", "relative error of the initial link translations "
                              "(fraction)"),
        "dynamics": ("`half` or `zero`", "half", "initial dynamic estimate: half the true "
                     "parameters, or zero"),
    },
    "controller": {
        "kind": ("string", "all", "`inverse-jacobian`, `transpose-jacobian`, `kinematic` or `all`"),
        "mode": ("`robust` or `paper`", "robust", "law mode: robust measures (docs/robust.md) "
                 "or the published laws. With more image rows than J*^ can have rank "
                 "(2N > min(n, r), r = 6 for three or more non-collinear points, 5 for two or "
                 "collinear points, 3 for one: the points move with one rigid twist) robust mode "
                 "uses the damped least-squares reference `q̇_r = Ĵ*^T (Ĵ*^ Ĵ*^T + λ² I)⁻¹ ẑ ẋ_r` "
                 "(λ = 1e-3 σ_1; outside Theorem 1); paper mode refuses a feature set whose J*^ "
                 "cannot have the rank eq. 22 divides by (rank bound below min(2N, n), e.g. 4 "
                 "points on the Panda) with a one-line error naming `--mode robust`"),
        "gains": ("table", "gains scaled to the arm", "overrides of the scaled gains, keys below"),
        "servo_time_constant": ("number >= 0", "0", "the velocity servo's time constant T [s] "
                                "the kinematic law's command leads, `q̇_r + T q̈_r` (robust mode; "
                                "0 or at least the control period; flag `--servo-time-constant`; "
                                "docs/robust.md)"),
    },
    "controller.gains": {
        "alpha": ("number", "scaled", "image-error gain α of ẋ_r = ẋ_d − α Δx [1/s]"),
        "K": ("number or list", "scaled", "feedback gain K of eq. 28 [N m s/rad] (diagonal)"),
        "K1": ("number or list", "scaled", "image feedback gain K1 of eq. 35, 2N x 2N (transpose law)"),
        "Gamma_d": ("number or list", "scaled", "adaptation gain Γ_d of the dynamic parameters "
                    "(eqs. 29, 36); 0 turns that adaptation off"),
        "Gamma_z": ("number or list", "scaled", "adaptation gain Γ_z of the depth parameters "
                    "(eqs. 30, 37)"),
        "Gamma_perp": ("number or list", "scaled", "adaptation gain Γ_z⊥ of the image "
                       "parameters (eqs. 31, 38)"),
    },
    "trajectory": {
        "type": ("string", "auto", "`auto`, `circle`, `ellipse`, `minimum-jerk`, `paper` (the "
                 "paper's circle) or `pose` (the image of the true arm moving along `q0 + "
                 "amplitude sin(2πt/period + 2πj/n)` per joint j: a target a rigid motion can "
                 "produce). `auto` is `pose` from 3 feature points on (a translated pixel circle "
                 "is not the image of any rigid motion of several points), else `circle`"),
        "amplitude": ("number", "0.1", "`pose`: joint amplitude [rad], at most 1"),
        "radius": ("number", "40", "circle radius [px]"),
        "radii": ("[a, b]", "[radius, radius]", "ellipse semi-axes [px]"),
        "period": ("number", "6", "period of the circle, ellipse or pose motion [s]"),
        "start_offset": ("number", "radius", "initial image error: distance of x(0) from the "
                         "trajectory's start [px]"),
        "center": ("list of numbers", "derived from x(0) and start_offset", "centre of the "
                   "circle or ellipse, [u, v] per point [px]"),
        "goal": ("list of numbers", "— (required for minimum-jerk)", "final image points "
                 "(u, v, ...) [px]"),
        "duration": ("number", "3", "duration of the minimum-jerk motion [s]"),
    },
    "run": {
        "duration": ("number", "20", "simulated time [s]"),
        "timing": ("`sampled` or `continuous`", "sampled", "timing mode: zero-order hold at the "
                   "control period, or the controller at every RK4 stage"),
        "control_period": ("number", "0.001", "control period [s] (an integer multiple of "
                           "integrator_step)"),
        "control_hz": ("number", "-", "control rate [Hz] instead of control_period (not both)"),
        "integrator_step": ("number", "0.001 (or the largest step <= 1 ms dividing the control "
                            "period)", "RK4 step of the plant [s]"),
        "torque_scale": ("number in (0, 10]", "1", "scale of the URDF's effort limits (0.3: 30 %)"),
        "out": ("string", "out/<scenario name>", "output folder (relative to the working folder)"),
    },
    "loop": {
        "predict_image": ("bool", "true", "latency compensation: every camera frame is moved "
                          "forward by the estimated image motion since its capture, and the law "
                          "gets the model image velocity (exact with exact estimates, a bounded "
                          "decaying perturbation otherwise)"),
        "observer_tau": ("number >= 0", "0.05", "time constant of the image observer that "
                         "blends each new frame in (with `predict_image`, for a camera slower "
                         "than the loop; outside Theorem 1: x is replaced by an estimate) [s]; "
                         "0: off"),
        "observer_bias": ("bool", "true", "the observer also learns the model's image-velocity "
                          "error"),
        "torque_stop": ("number >= 0", "10", "the run stops when a torque command exceeds this "
                        "many times its effort limit (torque laws, arms with finite limits); "
                        "0: off"),
        "governor": ("number in [0, 1)", "0", "reference governor: above this fraction of an "
                     "effort limit the desired trajectory slows (torque laws, finite limits; "
                     "keeps the proof while no torque is clipped); 0: off"),
    },
    "plant": {  # (flags --plant-damping, ... , --servo-lag of visadapt run override them)
        "damping": ("number >= 0", "0", "viscous damping of every joint [N m s/rad] "
                    "(`--plant mujoco`; flag `--plant-damping`)"),
        "armature": ("number >= 0", "0", "rotor inertia added to every joint [kg m^2] "
                     "(`--plant mujoco`; flag `--plant-armature`)"),
        "friction": ("number >= 0", "0", "dry (Coulomb) friction of every joint [N m] "
                     "(`--plant mujoco`; flag `--plant-friction`)"),
        "inertia_error": ("number in [0, 0.9]", "0", "every body's mass and inertia about its "
                          "centre of mass scaled by its own seeded factor in [1 - f, 1 + f] "
                          "(`--plant mujoco`; flag `--plant-inertia-error`)"),
        "seed": ("integer >= 0", "0", "seed of `inertia_error` (flag `--plant-seed`)"),
        "servo_lag": ("number >= 0", "0", "time constant of the velocity servo executing the "
                      "kinematic law's commands [s] (either plant; flag `--servo-lag`)"),
    },
    "sensing": {
        "camera_hz": ("number", "-", "camera frame rate [Hz], any value (frames timestamped, "
                      "held; default: a frame every control period)"),
        "latency_frames": ("integer >= 0", "0", "the frame delivered is k frames old"),
        "noise_px": ("number >= 0", "0", "Gaussian pixel noise sigma [px] (seeded)"),
        "quantize": ("boolean", "false", "round to integer pixels"),
        "velocity": ("`model` or `difference`", "model", "image velocity: true, or a filtered "
                     "difference of the delivered frames"),
        "velocity_filter": ("number >= 0", "0.01", "time constant of that filter [s]"),
        "dropout": ("number in [0, 1)", "0", "fraction of frames lost at random"),
        "dropout_burst": ("[start, duration]", "-", "every frame in [start, start + duration) "
                          "s is lost [s]"),
        "seed": ("integer", "0", "seed of the noise and the dropouts"),
    },
    "vision": {
        "detector": ("`aruco` or `apriltag`", "aruco", "measure through a rendered marker "
                     "on the end effector, detected by OpenCV (see docs/vision.md)"),
        "dictionary": ("string", "4x4_50 (aruco), apriltag_36h11 (apriltag)",
                       "the marker's dictionary, e.g. `6x6_250`"),
        "refine": ("`subpix`, `contour`, `apriltag` or `none`", "subpix",
                   "the detector's corner refinement"),
        "render": ("`tag` or `robot`", "tag", "the tag warped alone (fast), or the MuJoCo "
                   "scene with the arm (the arm can hide the marker)"),
        "features": ("`centre` or `marker`", "centre", "the marker's centre (one point) or "
                     "its four corners (the detector's order) as the feature points"),
        "camera_hz": ("number > 0", "30", "camera frame rate [Hz]"),
        "latency_frames": ("integer >= 0", "1", "the frame delivered is k frames old"),
        "noise": ("number >= 0", "0", "Gaussian noise on the rendered frames [grey levels]"),
        "exposure": ("number >= 0", "0", "`robot`: motion blur over this exposure [s]"),
        "exposure_noise": ("number >= 0", "0", "`robot`: per-frame gain noise (relative std)"),
        "marker_side": ("number > 0", "0.08", "the marker's black square [m]"),
        "marker_id": ("integer >= 0", "0", "the tag's id in its dictionary"),
        "standoff": ("number", "0.12 (robot), 0 (tag)", "the marker's centre this far from "
                     "the first feature point towards the camera [m]"),
        "drop": ("number in [0, 1)", "0", "fraction of frames with the marker hidden"),
        "seed": ("integer", "0", "seed of the noise, the exposure noise and the drops"),
    },
}


def markdown() -> str:
    """docs/scenario.md: one table per section, every key with type, default and meaning."""
    lines = [
        "# Scenario file reference",
        "",
        "<!-- generated by `python -m visadapt.experiments.scenarios.reference docs/scenario.md` from",
        "     src/visadapt/experiments/scenarios/reference.py; tests/test_docs.py checks it is current -->",
        "",
        "`visadapt run --scenario FILE.toml` reads these sections and keys; every one is",
        "optional except `[robot]` (`name` or `urdf`). An unknown key is an error that names",
        "the valid ones. A commented example: `examples/panda.toml`.",
        "",
        "The law's options sit in `[controller]`, the options of the loop around it in `[loop]`:",
        "a loop key in another section is an error that names `[loop]`. `[loop]` is robust",
        "mode's (the defaults below); in paper mode, which runs the paper's loop with all of",
        "them off, a `[loop]` key is refused.",
        "",
    ]
    for section, keys in KEYS.items():
        lines += [f"## [{section}]", "", "| key | type | default | meaning |", "|---|---|---|---|"]
        for key, (kind, default, meaning) in keys.items():
            lines.append(f"| `{key}` | {kind} | {default} | {meaning} |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    """``python -m visadapt.experiments.scenarios.reference [PATH]``: write (or print) the reference."""
    argv = sys.argv[1:] if argv is None else argv
    text = markdown()
    if argv:
        with open(argv[0], "w", encoding="utf-8") as fh:
            fh.write(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
