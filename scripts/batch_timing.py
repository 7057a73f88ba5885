"""What batched simulation buys (the "Many starts at once" section of docs/performance.md).

    python scripts/batch_timing.py [--robot paper_3dof] [--controller inverse-jacobian]
        [--samples 100] [--duration 20] [--repeats 3] [--map-robot panda] [--map-starts 20]
        [--map-duration 5]

Prints, on one process (no worker pool; CPU time of this process and wall time, medians over
``--repeats`` rounds, the variants timed in turns within each round):

* **phases**: where one single run's time goes: the plant (RK4 of Pinocchio's ABA, timed
  around every ``Plant.advance``) against the rest of the loop (measure, check, control,
  hold, adapt, record), and the bare costs of the rigid-body floor: one ``pinocchio.aba`` call
  and one ``abaInParallel`` call per start, on 1 thread;
* **sweep**: ``--samples`` starts of one law, as ``visadapt sweep --workers 1`` runs them one
  at a time, against the same samples in one batch (engines ``exact`` and ``pool``; the rows
  are checked equal);
* **agreement**: the ``pool`` engine against single runs (four robust-mode starts of the
  paper arm up to 80 px, 20 s, one of which diverges, and of the Panda, 5 s): each start's
  status and its largest image difference [px];
* **map**: ``--map-starts`` starts of the ``--map-robot`` arm for ``--map-duration`` s, one
  at a time and in one ``pool`` batch, extrapolated per start and simulated second to a
  1000-start, 20 s map on 2 processes.

The load average is printed before and after: timings on a shared machine are only comparable
within one run.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time

import numpy as np


def _clock():
    return time.perf_counter(), time.process_time()


def _since(start) -> tuple[float, float]:
    wall, cpu = _clock()
    return wall - start[0], cpu - start[1]


def _load() -> str:
    return " ".join(f"{v:.1f}" for v in os.getloadavg())


def phases(robot: str, law: str, duration: float) -> dict:
    """One single run's wall time split into the plant and the rest; ABA per call [µs]."""
    import pinocchio as pin

    from visadapt.experiments.scenarios.base import run
    from visadapt.experiments.sweep import build_scenario, make_specs
    from visadapt.sim.plant import TorquePlant

    sc = build_scenario(make_specs(robot, [law], "robust", 1, 30.0, 0, duration)[0])
    run(sc, law, duration=min(duration, 1.0))  # compiled kernels loaded
    spent = [0.0]
    plain = TorquePlant.advance

    def timed(self, period):
        t0 = time.perf_counter()
        plain(self, period)
        spent[0] += time.perf_counter() - t0

    TorquePlant.advance = timed
    try:
        t0 = time.perf_counter()
        res = run(sc, law)
        total = time.perf_counter() - t0
    finally:
        TorquePlant.advance = plain
    model = sc.robot.model
    data = model.createData()
    B = 100
    rng = np.random.default_rng(0)
    q = np.asfortranarray(rng.uniform(-1, 1, (model.nq, B)))
    v = np.asfortranarray(rng.uniform(-1, 1, (model.nv, B)))
    tau = np.asfortranarray(rng.uniform(-5, 5, (model.nv, B)))
    a = np.empty((model.nv, B), order="F")
    pool = pin.ModelPool(model, 1)
    t0 = time.perf_counter()
    for _ in range(100):
        pin.abaInParallel(1, pool, q, v, tau, a)
    pooled = (time.perf_counter() - t0) / (100 * B) * 1e6
    cols = [(q[:, i].copy(), v[:, i].copy(), tau[:, i].copy()) for i in range(B)]
    t0 = time.perf_counter()
    for _ in range(100):
        for qi, vi, ti in cols:
            pin.aba(model, data, qi, vi, ti)
    single = (time.perf_counter() - t0) / (100 * B) * 1e6
    local = np.column_stack([pin.aba(model, data, qi, vi, ti) for qi, vi, ti in cols])
    instants = round(res.metadata["duration_s"] / res.metadata["control_period_s"])
    return {"robot": robot, "law": law, "duration_s": duration, "instants": instants,
            "wall_s": total, "plant_s": spent[0], "us_per_instant": total / instants * 1e6,
            "plant_us_per_instant": spent[0] / instants * 1e6,
            "substeps": round(sc.control_period / sc.integrator_step),
            "aba_us": single, "aba_pool_us": pooled,
            "aba_pool_difference": float(np.abs(a - local).max())}


def phase_split(robot: str, law: str, duration: float) -> dict:
    """One single run's CPU time per control instant [µs] by phase: each phase's callable
    wrapped by a timer (the wrappers' own cost, timed on a no-op, is subtracted)."""
    import visadapt.sim.loop as loop_mod
    from visadapt.experiments.batched import batch_start
    from visadapt.experiments.sweep import build_scenario, make_specs
    from visadapt.sim.loop import run_loop
    from visadapt.sim.simulate import prepare_run

    sc = build_scenario(make_specs(robot, [law], "robust", 1, 30.0, 0, duration)[0])
    spent: dict = {}
    clock = time.process_time

    def timed(name, fn):
        def wrapper(*args):
            t0 = clock()
            out = fn(*args)
            spent[name] = spent.get(name, 0.0) + clock() - t0
            return out
        return wrapper

    noop = timed("noop", lambda: None)
    for _ in range(20000):
        noop()
    per_wrap = spent.pop("noop") / 20000
    out = {}
    for _ in range(2):  # the first run loads the compiled kernels
        spent.clear()
        s = batch_start(sc, law)
        lp, state0, _ = prepare_run(s.robot, s.camera, s.controller, s.trajectory, s.q0, s.dq0,
                                    s.duration, s.control_period, s.integrator_step, "sampled",
                                    None, s.torque_limits, None, None, s.loop, False)
        groups = {"control (law step)": [(lp.port, "control")],
                  "plant (RK4 of ABA)": [(lp.plant, "advance")],
                  "measure (camera model)": [(lp, "measure")], "target": [(lp, "target")],
                  "guard": [(lp.guard, n) for n in ("state", "depth", "output")],
                  "record": [(lp.record, n) for n in ("state", "measurement", "delivered",
                                                      "output", "applied")],
                  "hold": [(lp.plant, "hold")]}
        for name, parts in groups.items():
            for obj, attr in parts:
                setattr(obj, attr, timed(name, getattr(obj, attr)))
        plain_adapt = loop_mod.adapt
        loop_mod.adapt = timed("adapt (estimates)", plain_adapt)
        calls: dict = {}
        try:
            t0 = clock()
            run_loop(lp, "sampled", state0)
            total = clock() - t0
        finally:
            loop_mod.adapt = plain_adapt
        n = lp.n_periods + 1
        calls = {"guard": 3, "record": 5}
        wraps = sum(calls.get(k, 1) for k in groups) + 1
        phases = {k: (v / n - calls.get(k, 1) * per_wrap) * 1e6 for k, v in spent.items()}
        phases["loop itself"] = (total / n - wraps * per_wrap) * 1e6 - sum(phases.values())
        out = {"robot": robot, "law": law, "instants": n,
               "total_us": (total / n - wraps * per_wrap) * 1e6, "phases": phases}
    return out


def agreement(robot: str, law: str, starts: int, max_error: float, duration: float) -> list:
    """Per start: (single status, batched status, max |x_batch - x_single| [px]) of a
    ``pool`` batch against the single runs."""
    from visadapt.experiments.batched import batch_start
    from visadapt.experiments.scenarios.base import run
    from visadapt.experiments.sweep import build_scenario, make_specs
    from visadapt.sim.batch import simulate_batch

    scs = [build_scenario(s) for s in make_specs(robot, [law], "robust", starts, max_error, 0,
                                                 duration)]
    singles = [run(sc, law) for sc in scs]
    pooled = simulate_batch([batch_start(sc, law) for sc in scs], "pool")
    out = []
    for a, b in zip(singles, pooled, strict=True):
        n = min(a.t.size, b.t.size)
        out.append((a.status, b.status, float(np.nanmax(np.abs(a.x[:n] - b.x[:n])))))
    return out


def _same_rows(a, b, exact: bool) -> bool:
    for ra, rb in zip(a, b, strict=True):
        for k, va in ra.items():
            vb = rb[k]
            if k == "wall_time_s":
                continue
            if isinstance(va, float) and isinstance(vb, float):
                if math.isnan(va) and math.isnan(vb):
                    continue
                if va != vb and (exact or not math.isclose(va, vb, rel_tol=1e-6, abs_tol=1e-6)):
                    return False
            elif va != vb:
                return False
    return True


def sweep(robot: str, law: str, samples: int, duration: float, repeats: int) -> dict:
    """``samples`` starts one at a time vs one batch (exact, pool): medians [s]."""
    from visadapt.experiments.sweep import make_specs, run_sweep

    specs = make_specs(robot, [law], "robust", samples, 50.0, 0, duration)
    run_sweep(specs[:1], 1, progress=False)  # warm
    times = {"single": [], "exact": [], "pool": []}
    same = True
    for _ in range(repeats):
        start = _clock()
        ref = run_sweep(specs, 1, progress=False)
        times["single"].append(_since(start))
        for engine in ("exact", "pool"):
            start = _clock()
            rows = run_sweep(specs, 1, progress=False, batch=samples, engine=engine)
            times[engine].append(_since(start))
            same = same and _same_rows(ref, rows, exact=engine == "exact")
    med = {k: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v))
           for k, v in times.items()}
    return {"robot": robot, "law": law, "samples": samples, "duration_s": duration,
            "medians": med, "rows_equal": same}


def map_estimate(robot: str, law: str, starts: int, duration: float) -> dict:
    """Per start and simulated second, one at a time and in a pool batch; extrapolated."""
    from visadapt.experiments.sweep import make_specs, run_sweep

    specs = make_specs(robot, [law], "robust", starts, 50.0, 1, duration)
    run_sweep(specs[:1], 1, progress=False)
    out = {}
    for name, kw in (("single", {}), ("pool", {"batch": starts, "engine": "pool"})):
        start = _clock()
        rows = run_sweep(specs, 1, progress=False, **kw)
        wall, cpu = _since(start)
        out[name] = {"wall_s": wall, "cpu_s": cpu,
                     "cpu_per_start_s_per_sim_s": cpu / (starts * duration),
                     "map_1000x20s_on_2_processes_s": cpu / (starts * duration) * 1000 * 20 / 2,
                     "ok": sum(r["status"] == "ok" for r in rows)}
    return {"robot": robot, "law": law, "starts": starts, "duration_s": duration, **out}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="paper_3dof")
    ap.add_argument("--controller", default="inverse-jacobian")
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--map-robot", default="panda")
    ap.add_argument("--map-starts", type=int, default=20)
    ap.add_argument("--map-duration", type=float, default=5.0)
    ap.add_argument("--skip", nargs="*", default=(), choices=("phases", "agreement", "sweep", "map"))
    args = ap.parse_args()
    print(f"load average before: {_load()}  (cores: {os.cpu_count()})", flush=True)
    if "phases" not in args.skip:
        for robot in dict.fromkeys((args.robot, args.map_robot)):
            p = phases(robot, args.controller, args.map_duration)
            print(f"phases {robot} {args.controller} {p['duration_s']:g} s: "
                  f"{p['us_per_instant']:.1f} µs per control instant, of which the plant "
                  f"{p['plant_us_per_instant']:.1f} µs ({100 * p['plant_s'] / p['wall_s']:.0f} %, "
                  f"{p['substeps']} RK4 step(s) = {4 * p['substeps']} ABA); one ABA "
                  f"{p['aba_us']:.2f} µs (pinocchio.aba) / {p['aba_pool_us']:.2f} µs per start "
                  f"(abaInParallel, 1 thread; they differ by up to "
                  f"{p['aba_pool_difference']:.1g} rad/s^2)", flush=True)
    if "phases" not in args.skip:
        for robot in dict.fromkeys((args.robot, args.map_robot)):
            p = phase_split(robot, args.controller, args.map_duration)
            parts = ", ".join(f"{k} {v:.1f}" for k, v in
                              sorted(p["phases"].items(), key=lambda kv: -kv[1]))
            print(f"phase split {robot} {args.controller} (CPU µs per instant, total "
                  f"{p['total_us']:.1f}): {parts}", flush=True)
    if "agreement" not in args.skip:
        for robot, law, err, dur in (("paper_3dof", "inverse-jacobian", 80.0, 20.0),
                                     ("panda", "transpose-jacobian", 50.0, 5.0)):
            for single, batched, dx in agreement(robot, law, 4, err, dur):
                print(f"pool vs single {robot} {law} {dur:g} s: {single[:45]} | {batched[:45]} "
                      f"| max |dx| {dx:.2g} px", flush=True)
    if "sweep" not in args.skip:
        s = sweep(args.robot, args.controller, args.samples, args.duration, args.repeats)
        base = s["medians"]["single"]
        print(f"sweep {s['robot']} {s['law']} {s['samples']} x {s['duration_s']:g} s, one "
              f"process (median of {args.repeats}; rows equal: {s['rows_equal']}):", flush=True)
        for k, (w, c) in s["medians"].items():
            print(f"  {k:>6}: {w:7.2f} s wall, {c:7.2f} s CPU  (x{base[1] / c:.2f} CPU vs one at "
                  "a time)", flush=True)
    if "map" not in args.skip:
        m = map_estimate(args.map_robot, args.controller, args.map_starts, args.map_duration)
        for k in ("single", "pool"):
            r = m[k]
            print(f"map {m['robot']} {m['law']} {m['starts']} x {m['duration_s']:g} s {k}: "
                  f"{r['cpu_s']:.2f} s CPU ({r['ok']} ok); per start and simulated second "
                  f"{1e3 * r['cpu_per_start_s_per_sim_s']:.1f} ms CPU -> a 1000 x 20 s map on 2 "
                  f"processes ~{r['map_1000x20s_on_2_processes_s']:.0f} s", flush=True)
    print(f"load average after: {_load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
