"""The servo loop's update inside a 1 kHz robot loop (``visadapt bench`` material).

A user's loop on a Franka reads the state (blocking until the next 1 kHz cycle), calls
:meth:`~visadapt.servo.ServoLoop.update` and sends the command. Here the robot is franky-sim
(pip ``franky-sim``: libfranka's network protocol served by MuJoCo's FR3) running IN THE SAME
PROCESS, over loopback, behind :class:`~visadapt.drivers.franky.FrankyDriver` (pip
``franky-control``), so the update competes with the simulator's thread for the interpreter
as it would with a camera thread on a cell. The camera is computed from the simulator's
true joint state (30 Hz, one frame late, 0.5 px noise; a camera guess 5 cm and 10 % fx off,
a 30 px step). Only the ``update`` call is timed: its wall time (``time.perf_counter_ns``),
whose median and 99th percentile are what a control period must hold, and the CPU time of
the calling thread (``time.thread_time_ns``: without the time other processes took the core,
what a quiet machine would show, less the cache effects). The target: at
most 60 µs median and 200 µs p99 on a quiet machine. The table alone:
``python -m visadapt.experiments.bench.realtime [--quick] [--libfranka-priorities] [--spin]``
(the second keeps libfranka's real-time thread priorities, as on the robot's PC; ``--spin``:
the driver's ``read`` keeps the core while it waits);
``--replay``: :func:`replayed_row`, the same update without the simulator, timed back to
back and after a wait as long as the loop's, and the law's step inside it (where the
loop's time goes).
"""

from __future__ import annotations

import resource
import time

import numpy as np

__all__ = ["franky_rows", "franky_row", "franky_sim_server", "format_realtime", "MISSING",
           "replayed_row", "format_replayed"]

#: the reason the table gives when franky-sim or franky is not installed
MISSING = ("franky-sim or franky not installed (pip install franky-sim franky-control): "
           "no 1 kHz loop row")
Q_SIM = np.array([0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785])  # franky-sim's start pose [rad]


def franky_sim_server():
    """franky-sim's simulator and server, started in this process: ``(robot, server)``
    (``robot.hostname``: the loopback address a franky client connects to; stop the server
    with ``server.cleanup()``)."""
    from franky_sim import SimulationServer
    from franky_sim.mujoco_simulator import MujocoSimulator

    sim = MujocoSimulator()
    sim.init()
    robot = sim.add_robot()
    server = SimulationServer(sim)
    server.init()
    server.run_async()
    return robot, server


def franky_row(sim_robot, law: str, seconds: float, normal_priority: bool = True,
               wait: str = "sleep") -> dict:
    """One law for ``seconds`` [s] of the robot's clock against franky-sim's ``sim_robot``:
    the update's median, p99 and max wall time and its median and p99 CPU time [µs] (the
    first tick, the port's checked one, left out), the ticks, the robot-clock periods over
    1.5 ms (``late_ticks``), the status and the true image error over the last second [px];
    ``waited_pct``: the ticks [%] whose update blocked (its thread gave up the CPU: waiting for
    the interpreter lock another thread held), ``preempted_pct``: those whose thread the
    scheduler took the CPU from (Linux counts both per thread: ``getrusage``).
    ``normal_priority=False`` keeps libfranka's ``SCHED_FIFO`` threads (as on the robot's PC);
    ``wait``: how the driver's ``read`` waits (``"spin"``: keeps the core,
    :class:`~visadapt.drivers.franky.FrankyDriver`)."""
    from ...camera.features import FeatureMeasurement
    from ...camera.pinhole import PinholeCamera
    from ...drivers.franky import FrankyDriver
    from ...errors import Diverged, RuntimeFault
    from ...model.robot import load_robot
    from ...runtime.frames import CameraFrames
    from ...servo.loop import ServoLoop

    robot = load_robot("fr3", features=[[0.0, 0.0, 0.0]])
    p0 = robot.feature_positions(Q_SIM)[0]
    true_cam = PinholeCamera.look_at(eye=p0 + [0.9, 0.3, 0.5], target=p0, fx=800)
    guess = PinholeCamera.look_at(eye=p0 + [0.95, 0.3, 0.5], target=p0, fx=880)
    measure = FeatureMeasurement(robot, true_cam)
    frames = CameraFrames(30.0, 1, 0.5, 0.0, seed=1)
    kind = "velocity" if law == "kinematic" else "torque"
    clock, cpu = time.perf_counter_ns, time.thread_time_ns
    usage, me = resource.getrusage, resource.RUSAGE_THREAD
    times, cpus, ticks, err, waits = [], [], [], [], []
    with FrankyDriver(sim_robot.hostname, kind, state_timeout=5.0,
                      normal_priority=normal_priority, wait=wait) as driver:
        t, q, _ = driver.read()
        s = sim_robot._get_state()  # the simulator's true state (the camera's truth)
        x, dx, _ = measure(np.array(s.q), np.array(s.dq))
        goal = x + np.array([30.0, -20.0])
        servo = ServoLoop(robot, guess, law, target=goal, driver=driver)
        servo.start(q, x, t=t)
        fault = None
        try:
            while t < servo.t0 + seconds:
                t, q, dq = driver.read()
                s = sim_robot._get_state()
                qs, dqs = np.array(s.q), np.array(s.dq)
                x, dx, _ = measure(qs, dqs)
                xm, _, t_cap = frames(t, qs, dqs, x, dx)
                r0 = usage(me)
                c0, t0 = cpu(), clock()
                out = servo.update(t, q, dq, xm, x_time=t_cap)
                times.append(clock() - t0)
                cpus.append(cpu() - c0)
                r1 = usage(me)
                waits.append((r1.ru_nvcsw > r0.ru_nvcsw, r1.ru_nivcsw > r0.ru_nivcsw))
                driver.send(out.driver_command)
                ticks.append(t)
                err.append(float(np.linalg.norm(x - goal)))
        except (RuntimeFault, Diverged) as exc:  # (a stall on a loaded machine: reported)
            fault = f"{type(exc).__name__}: {exc}"
    us, cpu_us = np.array(times[1:]) * 1e-3, np.array(cpus[1:]) * 1e-3
    waited, preempted = np.array(waits[1:], dtype=float).reshape(-1, 2).mean(axis=0) * 100
    n_last = max(1, int(round(1.0 / servo.control_period)))
    return {"case": "franky_sim_1khz", "controller": law, "robot": "fr3", "seconds": seconds,
            "wait": wait,
            "ticks": len(times), "median_us": round(float(np.median(us)), 1),
            "p99_us": round(float(np.percentile(us, 99)), 1),
            "max_us": round(float(us.max()), 1),
            "cpu_median_us": round(float(np.median(cpu_us)), 1),
            "cpu_p99_us": round(float(np.percentile(cpu_us, 99)), 1),
            "waited_pct": round(float(waited), 2), "preempted_pct": round(float(preempted), 2),
            "late_ticks": int((np.diff(ticks) > 1.5e-3).sum()), "status": fault or servo.status,
            "error_last_s_px": round(float(np.mean(err[-n_last:])), 2),
            "target": "<= 60 us median, <= 200 us p99 (quiet machine)"}


def franky_rows(quick: bool = False, normal_priority: bool = True, wait: str = "sleep"
                ) -> list[dict]:
    """The bench's 1 kHz loop table: the inverse-Jacobian-like (torque) and kinematic
    (velocity) laws, 10 s each (``quick``: the torque law, 1 s), the driver waiting as
    ``wait`` says; ``[{"case": ..., "skipped": MISSING}]`` without franky-sim and franky."""
    try:
        import franky  # noqa: F401
        import franky_sim  # noqa: F401
    except ImportError:
        return [{"case": "franky_sim_1khz", "skipped": MISSING}]
    laws = ("inverse-jacobian",) if quick else ("inverse-jacobian", "kinematic")
    sim_robot, server = franky_sim_server()
    try:
        return [franky_row(sim_robot, law, 1.0 if quick else 10.0, normal_priority, wait)
                for law in laws]
    finally:
        server.cleanup()


def _recorded_ticks(law: str, seconds: float):
    """``(servo factory, start, ticks)``: the bench's camera and step on the fake FR3 (the
    driver's torque rate and gravity handling Franka's), ``seconds`` [s] of its closed loop
    recorded as ``(t, q, dq, x, t_cap)`` per tick."""
    from dataclasses import replace

    import pinocchio as pin

    from ...camera.features import FeatureMeasurement
    from ...camera.pinhole import PinholeCamera
    from ...drivers.franky import FR3_JOINTS, FRANKA_TORQUE_RATE
    from ...errors import RuntimeFault
    from ...model.robot import load_robot
    from ...runtime.frames import CameraFrames
    from ...servo.loop import ServoLoop
    from ..fake import FakeDriver

    robot = load_robot("fr3", features=[[0.0, 0.0, 0.0]])
    p0 = robot.feature_positions(Q_SIM)[0]
    true_cam = PinholeCamera.look_at(eye=p0 + [0.9, 0.3, 0.5], target=p0, fx=800)
    guess = PinholeCamera.look_at(eye=p0 + [0.95, 0.3, 0.5], target=p0, fx=880)
    measure, frames = FeatureMeasurement(robot, true_cam), CameraFrames(30.0, 1, 0.5, 0.0, seed=1)
    model = pin.Model(robot.model)  # (the arm compensates its gravity, as a Franka does)
    model.gravity.linear = np.zeros(3)
    driver = FakeDriver(replace(robot, model=model), "velocity" if law == "kinematic" else
                        "torque", q0=Q_SIM, joint_names=list(FR3_JOINTS))
    driver.torque_rate, driver.compensates_gravity = FRANKA_TORQUE_RATE, True
    x0 = measure(Q_SIM, np.zeros(7))[0]
    servo = ServoLoop(robot, guess, law, target=x0 + [30.0, -20.0], driver=driver)
    make = lambda: ServoLoop(robot, guess, law, target=x0 + [30.0, -20.0], driver=driver,  # noqa: E731
                             setup=servo.setup)  # (the law's set-up, built once)
    t, q, _ = driver.read()
    start = (q, x0, t)
    servo.start(*start)
    ticks = []
    while t < start[2] + seconds:
        t, q, dq = driver.read()
        x, dx, _ = measure(driver.plant.q, driver.plant.dq)
        xm, _, t_cap = frames(t, driver.plant.q, driver.plant.dq, x, dx)
        ticks.append((t, q, dq, xm, t_cap))
        driver.send(servo.update(t, q, dq, xm, x_time=t_cap).driver_command)
    if servo.status != "ok":  # (a stopped loop would time the safe command)
        raise RuntimeFault(f"the recorded loop stopped: {servo.status}")
    return make, start, ticks


def replayed_row(law: str, seconds: float = 3.0, gap_s: float = 8e-4, rounds: int = 3) -> dict:
    """Where the 1 kHz loop's update time goes: a closed loop on the fake FR3 recorded, then
    replayed through fresh servo loops (the same computation, no simulator, no other thread):
    back to back (``hot``), with a ``gap_s`` [s] sleep before each update (``gap``: a loop
    waiting asleep for the next robot state, the core free for other work meanwhile) and
    with a ``gap_s`` busy wait instead (``spin``: the core kept). Medians [µs] of the update
    and, inside it, of the law's step, the lowest of ``rounds`` rounds each."""
    make, start, ticks = _recorded_ticks(law, seconds)
    clock, sleep, best = time.perf_counter_ns, time.sleep, {}
    gap_ns = int(gap_s * 1e9)
    for _ in range(rounds):
        for mode in ("hot", "gap", "spin"):
            servo, steps, upd = make(), [], []
            servo.start(*start)
            step = servo._step

            def timed(*a, step=step, steps=steps):
                t0 = clock()
                out = step(*a)
                steps.append(clock() - t0)
                return out

            servo._step = timed
            for t, q, dq, xm, t_cap in ticks:
                if mode == "gap":
                    sleep(gap_s)
                elif mode == "spin":
                    end = clock() + gap_ns
                    while clock() < end:
                        pass
                t0 = clock()
                servo.update(t, q, dq, xm, x_time=t_cap)
                upd.append(clock() - t0)
            for name, v in ((f"{mode}_update_us", upd[1:]), (f"{mode}_step_us", steps)):
                best[name] = min(best.get(name, np.inf), float(np.median(v)) * 1e-3)
    return {"case": "replayed_1khz", "controller": law, "ticks": len(ticks), "gap_s": gap_s,
            **{k: round(v, 1) for k, v in best.items()}}


def format_replayed(rows: list[dict]) -> list[str]:
    """The replayed rows as text lines."""
    lines = ["", "update replayed (fake FR3, 30 Hz camera; hot: back to back, gap: a 0.8 ms "
             "sleep before each, spin: a 0.8 ms busy wait): median update / the law's step "
             "inside it"]
    for r in rows:
        lines.append(f"{r['controller']:>17}  hot {r['hot_update_us']:>6.1f} / "
                     f"{r['hot_step_us']:>5.1f} µs  gap {r['gap_update_us']:>6.1f} / "
                     f"{r['gap_step_us']:>5.1f} µs  spin {r['spin_update_us']:>6.1f} / "
                     f"{r['spin_step_us']:>5.1f} µs  ({r['ticks']} ticks)")
    return lines


def format_realtime(rows: list[dict]) -> list[str]:
    """The 1 kHz loop table as text lines."""
    lines = ["", "update inside a 1 kHz loop (franky + franky-sim in this process, FR3, "
             "30 Hz camera); target <= 60 µs median, <= 200 µs p99 on a quiet machine"]
    for r in rows:
        if "skipped" in r:
            lines.append(f"  {r['skipped']}")
            continue
        lines.append(f"{r['controller']:>17}  {r.get('wait', 'sleep'):>5}  {r['seconds']:>4.0f} s  "
                     f"median {r['median_us']:>6.1f} µs  p99 {r['p99_us']:>7.1f} µs  max {r['max_us']:>8.1f} µs  (CPU "
                     f"{r['cpu_median_us']:>6.1f} / {r['cpu_p99_us']:>6.1f} µs; waited "
                     f"{r['waited_pct']:.1f} %, preempted {r['preempted_pct']:.1f} %)  late ticks "
                     f"{r['late_ticks']:>4}  {r['error_last_s_px']:>5.2f} px  {r['status']}")
    return lines


def main(argv=None) -> int:
    """``python -m visadapt.experiments.bench.realtime [--quick] [--libfranka-priorities] |
    --replay``: print the realtime table (or the replayed ticks'); 2 and one line on a bad flag."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m visadapt.experiments.bench.realtime",
                                description="ServoLoop.update inside a 1 kHz loop with franky-sim in "
                                            "this process (docs/on_robot.md, the realtime table)")
    p.add_argument("--quick", action="store_true", help="a short run of each law")
    p.add_argument("--libfranka-priorities", action="store_true",
                   help="the loop and the server at libfranka's thread priorities")
    p.add_argument("--spin", action="store_true",
                   help="the driver's read spins (keeps the core) instead of sleeping")
    p.add_argument("--replay", action="store_true",
                   help="replay recorded 1 kHz ticks through the update, no server")
    args = p.parse_args(argv)
    if args.replay:
        rows = [replayed_row(law) for law in ("inverse-jacobian", "kinematic")]
        print("\n".join(format_replayed(rows)).lstrip())
    else:
        rows = franky_rows(quick=args.quick, normal_priority=not args.libfranka_priorities,
                           wait="spin" if args.spin else "sleep")
        print("\n".join(format_realtime(rows)).lstrip())
    return 0


if __name__ == "__main__":  # pragma: no cover - ``python -m visadapt.experiments.bench.realtime``
    raise SystemExit(main())
