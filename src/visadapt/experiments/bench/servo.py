"""How much the servo loop adds per update over the bare controller step (``visadapt bench``
material): the same law, state and measurement, timed both ways, in turns."""

from __future__ import annotations

import time

import numpy as np

from ...laws.state import Measurement, Reference
from ...model.robot import load_robot
from ...servo.loop import ServoLoop
from ...servo.run import run_servo
from ...sim.mujoco_plant import MujocoPlant
from ..scenarios.generic import arm_scenario

__all__ = ["servo_overhead"]


def servo_overhead(scenario, kind: str = "inverse-jacobian", steps: int = 2000,
                   record: bool = True, rounds: int = 5, frame_every: int = 33) -> dict:
    """Median times [us] on ``scenario``'s start state (its law and mode; in robust mode with
    the latency compensation):

    * ``step_us``: a bare loop on the controller: the target, the public ``step`` and
      ``state.advance`` (what a loop on the public API must do);
    * ``trusted_step_us``: the simulator's unchecked step alone;
    * ``update_us``: :meth:`ServoLoop.update` fed by a camera that delivers a new frame every
      ``frame_every`` ticks (33: a 30 Hz camera in a 1 kHz loop) and ``update_frame_us``
      with a new frame at every tick (the tracker's filter and the compensation's new-frame
      path every time);
    * ``overhead_us`` = ``update_us - step_us`` (and ``overhead_frame_us``);
      ``over_trusted_us`` = ``update_us - trusted_step_us``.

    The loops are timed in turns, ``rounds`` rounds of ``steps / rounds`` calls each, the
    lowest round median kept (the machine may be shared); the servo loop restarts before
    each round (the arm does not move here: its estimates would otherwise wind up)."""
    robot, camera = scenario.robot, scenario.camera
    q = np.array(scenario.q0, dtype=float)
    dq = np.full(robot.nv, 0.01)
    x = camera.project(robot.feature_positions(q)).ravel()
    frames = [x + 1e-6 * i for i in range(7)]  # (built here: not timed)
    servo = ServoLoop.from_scenario(scenario, kind, record=record)
    servo.start(q, x, t=0.0)
    ctrl = servo.controller
    xd, dxd, ddxd = servo.target(0.0)
    dx = np.zeros_like(x)
    state = servo.state
    clock = time.perf_counter_ns

    def bare(i):  # what a loop on the controller alone must do: target, step, integrate
        t = 1e-3 * i
        out = ctrl.step(state, Measurement(t, q, dq, x, dx), Reference(*servo.target(t)))
        state.advance(out.rates, 1e-3)

    ref = Reference(xd, dxd, ddxd)

    def trusted(i):
        ctrl.step_unchecked(state, Measurement(1e-3 * i, q, dq, x, dx), ref)

    def update(i):
        servo.update(1e-3 * i, q, dq, None if i % frame_every else frames[i % 7])

    def update_frame(i):
        servo.update(1e-3 * i, q, dq, frames[i % 7])

    fns = {"step_us": (bare, False), "trusted_step_us": (trusted, False),
           "update_us": (update, True), "update_frame_us": (update_frame, True)}
    best = dict.fromkeys(fns, np.inf)
    n = max(steps // rounds, 1)
    for _ in range(rounds):
        for name, (fn, restart) in fns.items():
            if restart:
                servo.start(q, x, t=0.0)
            times = np.empty(n)
            for j in range(n):
                t0 = clock()
                fn(j + 1)
                times[j] = clock() - t0
            best[name] = min(best[name], float(np.median(times)) * 1e-3)
    out = {"controller": kind, "robot": robot.name, "mode": scenario.mode,
           "frame_every": frame_every, **best,
           "overhead_us": best["update_us"] - best["step_us"],
           "overhead_frame_us": best["update_frame_us"] - best["step_us"],
           "over_trusted_us": best["update_us"] - best["trusted_step_us"], "record": record}
    return {k: (round(v, 2) if isinstance(v, float) else v) for k, v in out.items()}


def servo_rows(quick: bool = False) -> list[dict]:
    """The bench's servo table: :func:`servo_overhead` on the Panda (1 point, robust mode)
    for the inverse-Jacobian-like and kinematic laws, with the latency compensation and
    observer (the default) and without (``predict_image=False``)."""
    from dataclasses import replace


    sc = arm_scenario(load_robot("panda", features=[[0.0, 0.0, 0.1]]))
    plain = sc.with_(loop=replace(sc.loop, predict_image=False))
    rows = []
    for kind in ("inverse-jacobian", "kinematic"):
        for compensation, scen in ((True, sc), (False, plain)):
            row = servo_overhead(scen, kind, steps=500 if quick else 3000)
            row["compensation"] = compensation
            rows.append(row)
    return rows


def servo_mujoco_row(quick: bool = False, repeats: int = 2) -> dict | None:
    """The Panda's default scenario (20 s; 2 s with ``quick``) at 1 kHz through
    :func:`~visadapt.servo.run_servo` with MuJoCo as the plant (inverse-Jacobian-like law):
    the lowest wall time [s] of ``repeats`` runs of ``run_servo`` (loop start and plant reset
    included) and the lowest process CPU time ``cpu_s`` [s] (what the run costs when it has
    a core to itself: on a shared machine the wall time also counts the waits); None without
    the ``mujoco`` package."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return None
    import gc


    robot = load_robot("panda", features=[[0.0, 0.0, 0.1]])  # (the bench's panda_1khz case)
    sc = arm_scenario(robot, duration=2.0 if quick else 20.0)
    walls, cpus, res = [], [], None
    for _ in range(max(repeats, 1)):
        servo = ServoLoop.from_scenario(sc, "inverse-jacobian")
        plant = MujocoPlant(robot, servo.command_kind)
        gc.collect()
        cpu0 = time.process_time()
        res = run_servo(servo, plant, sc.camera, sc.duration, sc.q0, sc.dq0)
        cpus.append(time.process_time() - cpu0)
        walls.append(float(res.metadata["wall_time_s"]))
    wall = min(walls)
    return {"case": "panda_servo_mujoco", "controller": "inverse-jacobian",
            "simulated_s": sc.duration, "wall_s": round(wall, 3),
            "realtime_factor": round(sc.duration / wall, 2), "cpu_s": round(min(cpus), 3),
            "control_period_s": 0.001,
            "integrator_step_s": sc.integrator_step, "status": res.status}


def format_servo(rows: list[dict]) -> list[str]:
    """The servo table as text lines."""
    lines = ["", "servo loop update (Panda, 1 point; 30 Hz camera / a frame every tick)",
             f"{'controller':>17}  {'compensation':>12}  {'bare loop µs':>12}  {'update µs':>9}  "
             f"{'overhead µs':>11}  {'frame/tick µs':>13}  {'overhead µs':>11}"]
    for r in rows:
        lines.append(f"{r['controller']:>17}  {'on' if r['compensation'] else 'off':>12}  "
                     f"{r['step_us']:>12.1f}  {r['update_us']:>9.1f}  {r['overhead_us']:>11.1f}  "
                     f"{r['update_frame_us']:>13.1f}  {r['overhead_frame_us']:>11.1f}")
    return lines
