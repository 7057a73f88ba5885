"""Where ``visadapt paper`` spends its time end to end, and the floor under it.

    python scripts/paper_profile.py [--controller inverse-jacobian] [--duration 30] [--repeats 3]

Prints, each figure the lowest of ``--repeats`` fresh processes (Numba's cache warm: the
command runs once first), for ``visadapt paper --controller C --duration D --no-plots``:

* **end to end**: the command, as a user runs it (wall time of the process), and the same
  ended as ``sys.exit(main())``, through the interpreter's teardown of every module (which
  the command skips: :func:`visadapt.cli.main.command`);
* **start-up**, cumulative within one process: the interpreter, then importing numpy,
  pinocchio, scipy.linalg (the regressors' triangular solve), numba, the CLI
  (``visadapt.cli.main``), building the paper scenario, then Numba's first use in three parts:
  the kernel modules' compiled copies (:func:`visadapt._numerics.jit.compiled`, one
  dispatcher per kernel), Numba's runtime, and building the controller (which loads the cached
  kernels its law runs);
* **the simulation's floor**, in one process: the run's ``pinocchio.aba`` calls (instants x
  RK4 steps x 4 stages, on the paper arm) and its law steps (the compiled controller's
  unchecked step, as the loop calls it, on one instant's inputs, hot), against the simulation
  itself (``simulate`` without start-up).

The floor is the sum of what no change inside visadapt's loop removes: the imports, Numba's
first use, the ABA calls and the law steps. Timings on a shared machine are only comparable
within one run: the load average is printed before and after.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

_SPLIT = """
import time
t = [time.perf_counter()]
def lap():
    t.append(time.perf_counter())
import numpy; lap()
import pinocchio; lap()
import scipy.linalg; lap()
import numba; lap()
import visadapt.cli.main; lap()
from visadapt.experiments.scenarios.paper import paper_scenario
sc = paper_scenario(duration={duration}); lap()
from visadapt._numerics.jit import compiled
compiled(); lap()
from numba.core.registry import cpu_target
from numba.core.runtime import rtsys
rtsys.initialize(cpu_target.target_context); lap()
sc.controller({controller!r}); lap()
print(" ".join(repr(b - a) for a, b in zip(t, t[1:])))
"""

_PARTS = ("import numpy", "import pinocchio", "import scipy.linalg", "import numba",
          "import visadapt.cli.main (the rest of it)", "build the paper scenario",
          "Numba's first use: the kernel modules' compiled copies (jit.compiled)",
          "Numba's first use: its runtime (NRT)",
          "Numba's first use: building the controller (its cached kernels loaded)")


def _load() -> str:
    return " ".join(f"{v:.1f}" for v in os.getloadavg())


def _command(controller: str, duration: float, out: str) -> list:
    return [sys.executable, "-m", "visadapt.cli", "paper", "--controller", controller,
            "--duration", f"{duration:g}", "--no-plots", "--quiet", "--out", out]


#: the command as ``main()`` under ``sys.exit``: the interpreter's teardown included
_WITH_TEARDOWN = "import sys; from visadapt.cli.main import main; sys.exit(main())"


def end_to_end(controller: str, duration: float, repeats: int, out: str,
               teardown: bool = False) -> float:
    """Lowest wall time [s] of ``repeats`` fresh runs of the command (``teardown``: ending as
    ``sys.exit(main())``, through the interpreter's teardown of every module)."""
    cmd = _command(controller, duration, out)
    if teardown:
        cmd = [sys.executable, "-c", _WITH_TEARDOWN, *cmd[3:]]
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        best = min(best, time.perf_counter() - t0)
    return best


def interpreter(repeats: int) -> float:
    """Lowest wall time [s] of a fresh interpreter doing nothing."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True)
        best = min(best, time.perf_counter() - t0)
    return best


def start_up(controller: str, duration: float, repeats: int) -> list:
    """Per part of :data:`_PARTS`, the lowest [s] over ``repeats`` fresh processes."""
    code = _SPLIT.format(controller=controller, duration=duration)
    runs = []
    for _ in range(repeats):
        out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                             text=True)
        runs.append([float(v) for v in out.stdout.split()])
    return [min(col) for col in zip(*runs, strict=True)]


def floor(controller: str, duration: float) -> dict:
    """The simulation's parts in this process [s]: its ABA calls, its law steps, and
    ``simulate`` itself (the kernels loaded beforehand)."""
    import numpy as np
    import pinocchio as pin

    from visadapt.experiments.scenarios.base import run
    from visadapt.experiments.scenarios.paper import paper_scenario

    sc = paper_scenario(duration=duration)
    run(sc, controller, duration=0.1)  # kernels loaded
    t0 = time.perf_counter()
    res = run(sc, controller)
    sim = time.perf_counter() - t0
    instants = len(res.t)
    steps = round(sc.control_period / sc.integrator_step)
    model = sc.robot.model
    data = model.createData()
    q, v, tau = res.q[1].copy(), res.dq[1].copy(), np.ones(model.nv)
    n_aba = (instants - 1) * steps * 4
    t0 = time.perf_counter()
    for _ in range(n_aba):
        pin.aba(model, data, q, v, tau)
    aba = time.perf_counter() - t0
    from visadapt.laws.state import Measurement, Reference

    c = sc.controller(controller)  # the loop's call: the unchecked step on the law's state
    state = c.begin(0.0, q=res.q[0], x=res.x[0], x_d=res.x_d[0])
    m = Measurement(sc.control_period, q, v, res.x[1].copy(), res.dx[1].copy())
    r = Reference(res.x_d[1].copy(), res.dx_d[1].copy(), np.zeros(res.x_d.shape[1]))
    c.step_unchecked(state, m, r)
    t0 = time.perf_counter()
    for _ in range(instants):
        c.step_unchecked(state, m, r)
    law = time.perf_counter() - t0
    return {"instants": instants, "aba_calls": n_aba, "aba_s": aba, "law_s": law,
            "simulate_s": sim}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="inverse-jacobian")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=os.path.join("out", "paper_profile"))
    args = ap.parse_args()
    print(f"load average before: {_load()}  (cores: {os.cpu_count()})", flush=True)
    subprocess.run(_command(args.controller, args.duration, args.out), check=True,
                   capture_output=True)  # Numba's cache warm
    total = end_to_end(args.controller, args.duration, args.repeats, args.out)
    print(f"end to end: {total:.2f} s  ({' '.join(_command(args.controller, args.duration, args.out)[1:])}, "
          f"lowest of {args.repeats})", flush=True)
    slow = end_to_end(args.controller, args.duration, args.repeats, args.out, teardown=True)
    print(f"  ending through the interpreter's teardown instead (sys.exit(main())): {slow:.2f} s",
          flush=True)
    bare = interpreter(args.repeats)
    parts = start_up(args.controller, args.duration, args.repeats)
    print(f"start-up (lowest of {args.repeats} fresh processes): interpreter {bare:.3f} s",
          flush=True)
    for name, s in zip(_PARTS, parts, strict=True):
        print(f"  {name}: {s:.3f} s", flush=True)
    f = floor(args.controller, args.duration)
    print(f"simulation ({f['instants']} instants): simulate {f['simulate_s']:.2f} s; "
          f"{f['aba_calls']} pinocchio.aba calls {f['aba_s']:.2f} s "
          f"({1e6 * f['aba_s'] / f['aba_calls']:.2f} µs each); {f['instants']} law steps "
          f"{f['law_s']:.2f} s ({1e6 * f['law_s'] / f['instants']:.1f} µs each, hot)", flush=True)
    must = bare + parts[0] + parts[1] + parts[3] + sum(parts[6:]) + f["aba_s"] + f["law_s"]
    print(f"floor (interpreter, numpy, pinocchio, numba, Numba's first use, the ABA calls, the "
          f"law steps): {must:.2f} s; with scipy.linalg {must + parts[2]:.2f} s", flush=True)
    print(f"load average after: {_load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
