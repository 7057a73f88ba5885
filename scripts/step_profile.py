"""Where a compiled controller step spends its time (the breakdown of docs/performance.md).

    python scripts/step_profile.py [--robot panda] [--controller inverse-jacobian]

Prints, for one robust-mode step of the default scenario at its start state: the small
arrays Numba allocates per step (counted in a child process with ``NUMBA_NRT_STATS=1``,
which slows every allocation, so the timings run without it) and what one costs, the medians
of the step's parts (its Pinocchio calls, the two compiled kernels, a compiled no-op taking
the first kernel's arguments: the cost of the call itself, the Python pieces around them),
the numpy backend's Python-level calls per step and, in fresh processes, the start-up split
of ``visadapt paper`` (importing the CLI, building the first compiled controller).
It reads controller internals: a measuring tool, not an API.
"""

from __future__ import annotations

import argparse
import inspect
import os
import subprocess
import sys
import time

import numpy as np


def median_us(fn, n: int = 3000) -> float:
    times = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        fn()
        times[i] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def fresh(code: str, repeats: int = 3) -> float:
    """Seconds a fresh interpreter spends on ``code`` (the lowest of ``repeats``)."""
    runs = []
    for _ in range(repeats):
        out = subprocess.run([sys.executable, "-c", "import time; t0 = time.perf_counter()\n" + code
                              + "\nprint(time.perf_counter() - t0)"], capture_output=True,
                             text=True, check=True)
        runs.append(float(out.stdout.split()[-1]))
    return min(runs)


def python_rows(c, q, inputs) -> list:
    """The Python around the kernels, piece by piece (``laws/evaluation.py``)."""
    from visadapt.laws.step_result import StepResult

    layout, n = c._layout, c.n

    def views_and_result():
        out = np.empty(layout.out_size)
        v = [out[s] for s in layout.slices]
        return StepResult(np.empty(n), v[6], v[2], v[0], 0.0, v[5], v[3], v[4], False,
                          v[1].reshape(layout.shape_J))

    rest, rates = c.rest_gravity, np.zeros(c.initial_estimates.size)
    return [("Python: output buffer, its views, StepResult", median_us(views_and_result)),
            ("Python: the joint-limit band check", median_us(lambda: c.null_space.acting(q))),
            ("Python: the rest-gravity check and limit",
             median_us(lambda: rest.limit(rates, rest.call(q, None, inputs["dx_d"], inputs["ddx_d"], 0.1))))]


def _allocate(k):
    acc = 0.0
    for i in range(k):
        a = np.empty(7)
        a[0] = i
        acc += a[0]
    return acc


def allocation_ns() -> float:
    """Nanoseconds a compiled kernel spends on one small array (allocated, written, freed)."""
    import numba

    allocate = numba.njit(cache=True)(_allocate)
    allocate(1)
    return (median_us(lambda: allocate(1000), 300) - median_us(lambda: allocate(0), 300)) * 1e3 / 1000


def numpy_calls(sc, law: str, state, inputs) -> tuple[float, list]:
    """Python-level calls per numpy-backend step on ``state`` (the compiled controller's,
    started: the same layout) (cProfile; numpy's operators are not calls) and the five
    functions with the most own time."""
    import cProfile
    import pstats

    from visadapt.laws.state import Measurement, Reference

    c = sc.controller(law, backend="numpy")
    m = Measurement(0.1, *(inputs[k] for k in ("q", "dq", "x", "dx")))
    r = Reference(*(inputs[k] for k in ("x_d", "dx_d", "ddx_d")))
    c.step(state, m, r)
    prof, k = cProfile.Profile(), 100
    prof.enable()
    for _ in range(k):
        c.step(state, m, r)
    prof.disable()
    stats = pstats.Stats(prof)
    own = sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:5]
    return stats.total_calls / k, [f"{fn[2]} ({v[1] / k:.0f}x)" for fn, v in own]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--controller", default="inverse-jacobian")
    ap.add_argument("--repeats", type=int, default=3,
                    help="fresh processes per start-up figure (the lowest is printed)")
    ap.add_argument("--allocations-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()

    from visadapt._numerics.jit import numba_available

    if not numba_available():
        print("step_profile.py profiles the compiled kernels and needs Numba: "
              "pip install -e '.[fast]' (scripts/install.sh installs it)", file=sys.stderr)
        return 2
    import numba
    from numba.core.runtime import rtsys

    from visadapt.experiments.scenarios.generic import arm_scenario
    from visadapt.laws import law as plain_law
    from visadapt.laws.stage_records import POSTURE
    from visadapt.model.robot import load_robot

    sc = arm_scenario(load_robot(args.robot))
    c = sc.controller(args.controller, backend="numba")
    q, n = sc.q0.copy(), c.n
    dq = np.full(n, 0.01)
    x = sc.camera.project(sc.robot.feature_positions(q)).ravel()
    xd, dx, dxd, ddxd = x + 3.0, np.zeros_like(x), np.ones_like(x), np.zeros_like(x)
    c.start(0.0, q=q, x=x, x_d=xd)
    inputs = dict(q=q, dq=dq, x=x, dx=dx, x_d=xd, dx_d=dxd, ddx_d=ddxd)
    c.step(0.1, **inputs)
    if args.allocations_only:
        before = rtsys.get_allocation_stats().alloc
        c.step(0.1, **inputs)
        print(rtsys.get_allocation_stats().alloc - before)
        return 0
    allocs = subprocess.run([sys.executable, __file__, "--robot", args.robot, "--controller",
                             args.controller, "--allocations-only"], capture_output=True, text=True,
                            check=True, env=dict(os.environ, NUMBA_NRT_STATS="1")).stdout.split()[-1]

    kin, torque = c.image.kin, c.uses_dynamics
    layout = c._layout
    est = c.estimates
    ks_options, ds_consts, resting = c._options(c.state)  # the kernels' options of the state
    optional = c._no_optional
    if c.null_space.acting(q):  # a joint in its limit band: the joint-limit term's input
        optional = np.empty(layout.optional_size)
        c.null_space.fill(layout.optional(optional, POSTURE), q, dq)
    else:
        ks_options = resting
    out = np.empty(layout.out_size)
    views = layout.outputs(out)  # z_hat, J, error, dq_r, ddq_r, s, rates, velocities
    kargs = (*kin.raw(q), optional, est, q, dq, x, dx, xd, dxd, ddxd, 0.1, out,
             layout.consts, layout.ints, ks_options)
    names = list(inspect.signature(plain_law.kinematic_stage).parameters)
    ns: dict = {}
    exec(f"def noop({', '.join(names)}):\n    return 0.0, 0.0, -1\n", ns)
    noop = numba.njit(ns["noop"])
    noop(*kargs)
    rows = [("public step", median_us(lambda: c.step(0.1, **inputs))),
            ("Pinocchio: joint Jacobians + kinematic regressor", median_us(lambda: kin.raw(q))),
            ("first kernel (kinematic_stage)", median_us(lambda: c._stage_kernels.kinematic_stage(*kargs))),
            ("  of it the call: a no-op with its arguments", median_us(lambda: noop(*kargs)))]
    if torque:
        dq_r, ddq_r, vel = views[3], views[4], views[7]
        Ys = c.dynamics.raw(q, dq, dq_r, ddq_r, vel)
        tau, rates = np.empty(n), np.empty(est.size)
        rows += [("Pinocchio: torque regressors", median_us(lambda: c.dynamics.raw(q, dq, dq_r, ddq_r, vel))),
                 ("  at rest only: the gravity call", median_us(lambda: c.dynamics.gravity_call(q, Ys))),
                 ("  at rest only: the gravity call and the rest gain",
                  median_us(lambda: c.rest_gravity.limit(rates, c.dynamics.gravity_call(q, Ys)))),
                 ("torque kernel (dynamic_stage)",
                  median_us(lambda: c._torque.dynamic_stage(*Ys, np.zeros((0, 0)), est, views[5], views[1], 0.0,
                                                            tau, rates, *ds_consts)))]
    rows += python_rows(c, q, inputs)
    print(f"{args.robot}, {args.controller}, robust mode: {allocs} arrays allocated per step "
          f"(one small array allocated and freed in a compiled kernel: {allocation_ns():.0f} ns)")
    for name, us in rows:
        print(f"  {name:52s} {us:6.1f} us")
    calls, top = numpy_calls(sc, args.controller, c.state, inputs)
    print(f"numpy backend: {calls:.0f} Python-level calls per step; most own time: " + ", ".join(top))
    imp = fresh("import visadapt.cli.main", args.repeats)
    first = fresh("import visadapt.cli.main\nfrom visadapt.experiments.scenarios.paper import paper_scenario\n"
                  "sc = paper_scenario()\nt1 = time.perf_counter()\nsc.controller('inverse-jacobian')\n"
                  "t0 = t1", args.repeats)
    print(f"start-up (fresh processes, lowest of {args.repeats}): import visadapt.cli.main {imp:.2f} s, "
          f"first compiled controller (Numba's first use, cache warm) {first:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
