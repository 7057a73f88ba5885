"""A long held set-point under camera noise: does each estimate stay put?

The scenario of ``docs/robust.md`` ("Reproducing the numbers", ``held_setpoint``) on any arm:
the arm's default scenario (robust mode, the CLI's wrong estimates), the image point held
20 px from where it starts, a 30 Hz camera one frame late with 0.5 px noise. For each law it
prints the RMS image error over every 60 s window, the relative move of each estimate block
between half the run and its end, ``|a(T) - a(T/2)| / |a(T/2)|`` for a_z, a_z_perp and a_d,
the smallest sigma_min(J*^) and the status.

    python scripts/long_setpoint.py --robot panda --duration 600
    python scripts/long_setpoint.py --robot ur5 --law kinematic --duration 300 --robust KEY=VALUE
    python scripts/long_setpoint.py --robot panda --law inverse-jacobian --duration 60 --split

``--robust KEY=VALUE`` (repeatable) overrides a field of the scenario's
:class:`visadapt.laws.Robustness` (a number, or true/false), for the "without" rows.
``--split`` also prints, for a torque law, where the dynamic estimates moved over the second
half (:func:`gravity_split`).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

import numpy as np

from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.model.robot import load_robot
from visadapt.runtime.trajectories import Constant
from visadapt.sim.sensors import SensorModel

LAWS = ("inverse-jacobian", "transpose-jacobian", "kinematic")
WINDOW = 60.0  # [s]


def setpoint_scenario(robot: str, duration: float, offset_px: float = 20.0, **robust):
    """``robot``'s default scenario with the image point held ``offset_px`` [px] from its
    start image (its gains sized for that target); ``robust`` overrides fields of its
    Robustness."""
    arm = load_robot(robot)
    sc = arm_scenario(arm, duration=duration)
    x0 = sc.camera.project(arm.feature_positions(sc.q0), check=False).ravel()
    target = x0 + np.tile([offset_px, 0.0], x0.size // 2)
    sc = arm_scenario(arm, duration=duration, trajectory=Constant(target))
    return sc.with_(robust=replace(sc.robust, **robust))


def held_setpoint(robot: str, law: str, duration: float, offset_px: float = 20.0, **robust):
    """``law`` on :func:`setpoint_scenario` for ``duration`` [s] at 30 Hz, one frame late,
    0.5 px noise. The :class:`~visadapt.sim.SimulationResult`."""
    sensors = SensorModel(noise_px=0.5, frame_period=1 / 30, latency_frames=1)
    return run(setpoint_scenario(robot, duration, offset_px, **robust), law, sensors=sensors)


def moved(a: np.ndarray, t: np.ndarray, t0: float) -> float:
    """``|a(end) - a(t0)| / |a(t0)|`` of an estimate block (T, m); NaN if empty or not reached."""
    if a.size == 0 or a.shape[1] == 0 or t[-1] < t0:
        return float("nan")
    k = int(np.searchsorted(t, t0))
    ref = float(np.linalg.norm(a[k]))
    return float(np.linalg.norm(a[-1] - a[k])) / ref if ref > 0 else float("nan")


def window_rms(res, window: float = WINDOW) -> list[float]:
    """RMS of the per-point image error [px] over each ``window`` [s] of the run."""
    e = res.error_norm / np.sqrt(max(res.x.shape[1] // 2, 1))
    out = []
    for lo in np.arange(0.0, res.t[-1] - 1e-9, window):
        sel = (res.t >= lo) & (res.t < lo + window)
        if np.any(sel):
            out.append(float(np.sqrt(np.mean(e[sel] ** 2))))
    return out


#: the arms and durations [s] of docs/robust.md's table (``scripts/doc_tables.py long-setpoint``)
TABLE_RUNS = (("panda", 600.0), ("ur5", 600.0), ("xarm7", 600.0))


def cells(robot: str, law: str, res) -> list[str]:
    """A table row's cells: arm, law, the RMS per window, the three blocks' moves, min
    sigma_min, status (a run that ended early: its moves over the second half of the time it
    lasted)."""
    t_half = 0.5 * float(res.t[-1])
    rms = " / ".join(f"{v:.2f}" for v in window_rms(res))
    moves = [moved(getattr(res, name), res.t, t_half) for name in ("a_z_hat", "a_zperp_hat", "a_d_hat")]
    return [robot, law, rms, *("-" if np.isnan(m) else f"{100 * m:.2f} %" for m in moves),
            f"{np.nanmin(res.sigma_min):.3g}", res.summary()["status"]]


def table_cells(run: tuple[str, float, str]) -> list[str]:
    """The cells of one (arm, duration [s], law) of :data:`TABLE_RUNS` with the defaults."""
    robot, duration, law = run
    return cells(robot, law, held_setpoint(robot, law, duration))


def gravity_split(robot: str, law: str, res, **robust) -> str:
    """Where a_d moved between T/2 and T, in the norm of ``Gamma_d^-1`` (the one of V1) and
    relative to a_d(T/2) in it: the move's components in the range of ``Gamma_d Y_g(q(T))^T``,
    the directions the held pose's gravity torque observes, and in the null space of
    ``Y_g(q(T))``, which it does not (orthogonal in that norm: their squares add up to the
    move's); and the gravity columns' own share of the update,
    ``int_{T/2}^{T} G(q) Y_g(q)^T s dt`` (G the rest gain's, :mod:`visadapt.adaptation.rest_gravity`),
    from the recorded q and s (the rest of the move
    is the inertia and velocity columns' ``Y_d - Y_g``, less the box's clipping). Gamma_d is the
    set-point scenario's (:func:`setpoint_scenario`)."""
    sc = setpoint_scenario(robot, float(res.t[-1]), **robust)
    dyn, G = sc.dynamics, sc.controller(law).gain_matrices.Gamma_d
    zero = np.zeros(dyn.nv)
    k = int(np.searchsorted(res.t, 0.5 * float(res.t[-1])))
    move = res.a_d_hat[-1] - res.a_d_hat[k]
    Yg = dyn.compute(res.q[-1], zero, zero, zero)
    seen = G @ Yg.T @ np.linalg.solve(Yg @ G @ Yg.T, Yg @ move)  # Gamma_d^-1-orthogonal projection
    rest = sc.controller(law).rest_gravity  # the rest gain g(q) scales the gravity update

    def gravity_rate(q, s):
        Yg = dyn.compute(q, zero, zero, zero)
        if not rest.limited:  # the measure off: Gamma_d itself
            return Yg.T @ s
        return rest.rest_gain(dyn.gravity_call(q, dyn.raw(q, zero, zero, zero, np.zeros((2, zero.size))))) * (Yg.T @ s)

    drive = sum(gravity_rate(res.q[i], res.s[i]) for i in range(k, res.t.size - 1))
    drive = G @ drive * float(res.t[1] - res.t[0])

    def size(v):
        return float(np.sqrt(v @ np.linalg.solve(G, v)))

    ref = size(res.a_d_hat[k])
    pct = [100 * size(v) / ref for v in (move, seen, move - seen, drive)]
    return ("a_d move (Gamma_d^-1 norm) {:.2f} %: in range(Gamma_d Y_g^T) {:.2f} %, in null(Y_g) {:.2f} %; "
            "gravity columns' update {:.2f} %".format(*pct))


def row(robot: str, law: str, res, wall: float) -> str:
    """One markdown table row, with the run's wall time [s]."""
    return "| " + " | ".join(cells(robot, law, res) + [f"{wall:.0f} s"]) + " |"


def _value(text: str):
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    return float(text)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", default="panda")
    p.add_argument("--law", choices=LAWS + ("all",), default="all")
    p.add_argument("--duration", type=float, default=600.0, help="[s]")
    p.add_argument("--robust", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--header", action="store_true", help="print the table header first")
    p.add_argument("--split", action="store_true", help="torque laws: where a_d moved (gravity_split)")
    args = p.parse_args(argv)
    overrides = {}
    for item in args.robust:
        key, _, value = item.partition("=")
        overrides[key] = _value(value)
    if args.header:
        print(f"| arm | law | RMS per {WINDOW:.0f} s [px] | move a_z (T/2 -> T) | a_z_perp | a_d | "
              "min sigma_min(J*^) | status | wall |")
        print("|---|---|---|---|---|---|---|---|---|")
    for law in LAWS if args.law == "all" else (args.law,):
        start = time.perf_counter()
        res = held_setpoint(args.robot, law, args.duration, **overrides)
        print(row(args.robot, law, res, time.perf_counter() - start), flush=True)
        if args.split and res.a_d_hat.shape[1]:
            print("  " + gravity_split(args.robot, law, res, **overrides), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
