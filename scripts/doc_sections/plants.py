"""The table of docs/robust.md's "Plants the model lacks": every law on the MuJoCo twin of each
arm with what a real arm has and its URDF lacks, all at once (``visadapt run --plant mujoco``
with the ``--plant-*`` and ``--servo-lag`` flags, :mod:`visadapt.sim.imperfections`).

The perturbations of an arm follow from its URDF's effort limits (:func:`perturbations`); the
options hold one value for every joint, so the weakest drive (the smallest limit ``tau_w``
[N m]) sets the scale of the torques they cost, and the strongest (``tau_max``) that of the
rotor inertia its gearbox reflects:

* damping ``0.1 s * tau_w`` [N m s/rad]: at 0.5 rad/s the weakest drive spends 5 % of its
  limit on it;
* dry friction ``0.05 * tau_w`` [N m]: a few per cent of the drive's torque;
* armature ``0.1 kg m^2 * tau_max / 87 N m``: a geared motor's reflected rotor inertia
  ``J_m N^2`` grows with the drive; 0.1 kg m^2 at the Panda's 87 N m;
* every body's mass and inertia off by a seeded factor in [0.7, 1.3] (``INERTIA_ERROR``);
* the kinematic law's commands executed by a first-order velocity servo of ``SERVO_LAG`` [s],
  with the law told nothing, and with the lag declared (``--servo-time-constant``).
"""

from __future__ import annotations

from .common import LAW_HEADER, LAWS, header, px, table
from .simulations import runs

#: (row label, --robot) of the arms the table covers
PLANT_ARMS = (("Panda", "panda"), ("UR5", "ur5"), ("Kinova", "kinova"), ("Z1", "z1"),
              ("xArm7", "xarm7"))
DURATION = 60.0  # [s]
INERTIA_ERROR = 0.3  # fraction
PLANT_SEED = 0
SERVO_LAG = 0.2  # [s]: a position-controlled arm executing velocity commands (speedj)
#: the Panda's drive [N m] and the reflected rotor inertia [kg m^2] it is scaled from
REFERENCE_DRIVE, REFERENCE_ARMATURE = 87.0, 0.1


def _two_digits(value: float) -> float:
    return float(f"{value:.2g}")


def perturbations(robot: str) -> dict:
    """The ``--plant-*`` values of ``robot`` (module docstring): ``damping`` [N m s/rad],
    ``armature`` [kg m^2], ``friction`` [N m], to two significant digits, from the finite
    effort limits of its URDF."""
    import numpy as np

    from visadapt.model.robot import load_robot
    from visadapt.sim.plant import default_torque_limits

    limits = default_torque_limits(load_robot(robot).model)
    limits = limits[np.isfinite(limits) & (limits > 0)]
    if limits.size == 0:
        raise SystemExit(f"doc_tables: {robot} has no effort limits to scale the plant's perturbations by")
    weakest, strongest = float(limits.min()), float(limits.max())
    return {"damping": _two_digits(0.1 * weakest), "friction": _two_digits(0.05 * weakest),
            "armature": _two_digits(REFERENCE_ARMATURE * strongest / REFERENCE_DRIVE)}


def plant_argv(robot: str, duration: float = DURATION, friction: bool = True) -> list[str]:
    """``visadapt run`` arguments of ``robot`` on its perturbed MuJoCo twin (robust mode, the
    CLI's default wrong estimates, the velocity servo lagging by ``SERVO_LAG``; ``friction``
    False: without the dry friction)."""
    p = perturbations(robot)
    return ["run", "--robot", robot, "--plant", "mujoco", "--duration", f"{duration:g}",
            "--plant-damping", f"{p['damping']:g}", "--plant-armature", f"{p['armature']:g}",
            "--plant-friction", f"{p['friction'] if friction else 0:g}",
            "--plant-inertia-error", f"{INERTIA_ERROR:g}", "--plant-seed", str(PLANT_SEED),
            "--servo-lag", f"{SERVO_LAG:g}"]


def _max_after(res, start: float) -> float:
    """max |x - x_d| per point [px] over the run's instants at or after ``start`` [s]."""
    import numpy as np

    late = res.error_norm[res.t >= start - 1e-9]
    return float(np.nanmax(late)) / res.n_points ** 0.5 if late.size else float("nan")


def run_row(label: str, law: str, res, plant: str) -> list:
    """One row of the table: the run ``res`` of ``law``: RMS per point over its last 5 s, the
    largest error per point over its second half and over the whole run [px], its status."""
    s = res.summary()
    half = 0.5 * float(res.t[-1]) if res.t.size else 0.0
    return [label, law, plant, px(s["rms_per_point_last_5s_px"]), px(_max_after(res, half), 2),
            px(s["max_error_px"] / res.n_points ** 0.5, 2), s["status"].split(":")[0]]


def arm_rows(label: str, robot: str, duration: float = DURATION) -> list[list]:
    """The five runs of ``robot``: the two torque laws, the kinematic law on the lagging servo
    without and with the lag declared, and declared without the dry friction (what the
    friction costs the law on a servo whose drive rejects it: docs/robust.md)."""
    p = perturbations(robot)
    plant = f"{p['damping']:g} / {p['armature']:g} / {p['friction']:g}"
    argv = plant_argv(robot, duration)
    lead = ["--controller", "kinematic", "--servo-time-constant", f"{SERVO_LAG:g}"]
    found = runs([*argv, "--controller", "all"])
    led = runs([*argv, *lead])["kinematic"]
    smooth = runs([*plant_argv(robot, duration, friction=False), *lead])["kinematic"]
    names = dict(zip(LAWS, LAW_HEADER, strict=True))
    rows = [run_row(label, names[law], found[law], plant) for law in LAWS[:2]]
    kinematic = f"kinematic, {SERVO_LAG:g} s lag"
    rows.append(run_row(label, kinematic, found["kinematic"], plant))
    rows.append(run_row(label, f"{kinematic} declared", led, plant))
    rows.append(run_row(label, f"{kinematic} declared, no dry friction", smooth,
                        f"{p['damping']:g} / {p['armature']:g} / 0"))
    return rows


@header("arm", "law", "damping N m s/rad / armature kg m² / friction N m", "RMS per point, last 5 s",
        "max, second half", "max", "status")
def perturbed_plants(duration: float = DURATION, arms=PLANT_ARMS) -> str:
    """`visadapt run --robot R --plant mujoco --plant-damping .. --servo-lag 0.2` (60 s, every
    law; the kinematic law also with `--servo-time-constant 0.2`) per arm."""
    rows = [row for label, robot in arms for row in arm_rows(label, robot, duration)]
    return table(perturbed_plants.header, rows)
