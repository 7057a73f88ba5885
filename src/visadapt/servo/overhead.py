"""How much the servo loop adds per update over the bare controller step (``visadapt bench``
material): the same law, state and measurement, timed both ways."""

from __future__ import annotations

import time

import numpy as np

__all__ = ["servo_overhead"]


def servo_overhead(scenario, kind: str = "inverse-jacobian", steps: int = 2000,
                   record: bool = True) -> dict:
    """Median times [us] on ``scenario``'s start state: ``step_us``, a bare loop on the
    controller (target, public ``step``, ``set_estimates``: what the README's old snippet
    did); ``trusted_step_us``, the simulator's unchecked step alone; ``update_us``,
    :meth:`ServoLoop.update` with a new frame every tick; ``overhead_us`` = update - bare."""
    from .loop import ServoLoop

    robot, camera = scenario.robot, scenario.camera
    q = scenario.q0
    dq = np.full(robot.nv, 0.01)
    x = camera.project(robot.feature_positions(q)).ravel()
    servo = ServoLoop.from_scenario(scenario, kind, record=record)
    servo.start(q, x, t=0.0)
    ctrl = servo.controller
    xd, dxd, ddxd = servo.target(0.0)
    dx = np.zeros_like(x)

    tick = [0]

    def median(fn):  # lowest of 5 rounds' medians (the machine is shared)
        best = np.inf
        for _ in range(5):
            times = np.empty(steps // 5)
            for i in range(times.size):
                tick[0] += 1
                t0 = time.perf_counter()
                fn(tick[0])
                times[i] = time.perf_counter() - t0
            best = min(best, float(np.median(times) * 1e6))
        return best

    est = ctrl.estimates

    def bare(i):  # what a loop on the controller alone must do: target, step, integrate
        t = 1e-3 * i
        x_d, dx_d, ddx_d = servo.target(t)
        out = ctrl.step(t, q=q, dq=dq, x=x, dx=dx, x_d=x_d, dx_d=dx_d, ddx_d=ddx_d)
        ctrl.set_estimates(est + 1e-3 * out.rates)

    step = median(bare)
    trusted = median(lambda i: ctrl._step_trusted(1e-3 * i, q, dq, x, dx, xd, dxd, ddxd))
    ctrl.set_estimates(servo.est0)
    update = median(lambda i: servo.update(1e-3 * (i + 1), q, dq, x + 1e-6 * (i % 7)))
    return {"controller": kind, "robot": robot.name, "step_us": step, "trusted_step_us": trusted,
            "update_us": update, "overhead_us": update - step, "record": record}
