"""Robustness maps: many random starts, run in parallel (local cores or a Dask cluster).

Each sample draws an initial image error between 0 and a maximum (a random direction in the
image; the start configuration is solved on the true camera model so that x(q0) sits that far
from the desired trajectory's start) and, on any arm other than the paper's, wrong initial
estimates as in :func:`visadapt.experiments.scenarios.generic.arm_scenario` (seeded per sample). A failed
sample is a row with its status, never a lost sweep.

    visadapt sweep --robot panda --controller all --mode robust --samples 40 \\
        --max-initial-error 100 [--out DIR] [--dask tcp://127.0.0.1:8786]

writes ``sweep.csv`` and ``sweep.png`` into ``out/sweep_<robot>_<mode>/`` unless ``--out``
names another folder.
"""

from __future__ import annotations

import csv
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import Interrupted
from ..model.robot import load_robot
from ..runtime.convergence import converged, convergence_limit_px
from .batched import map_batches
from .parallel import map_parallel, raise_if_interrupted
from .scenarios.base import run
from .scenarios.generic import arm_scenario, configuration_for_image
from .scenarios.paper import paper_scenario

CSV_COLUMNS = ("sample", "controller", "mode", "seed", "initial_error_px",
               "rms_error_last_5s_px", "rms_per_point_last_5s_px", "final_error_px", "max_error_px",
               "min_sigma_Jstar_hat", "converged", "status", "wall_time_s")
#: the per-point mark of a noise-free sample [px] (:mod:`visadapt.runtime.convergence`)
CONVERGED_PX = convergence_limit_px(0.0)
#: most samples per law of one sweep
MAX_SAMPLES = 100_000


@dataclass(frozen=True)
class SampleSpec:
    """What one sample runs (plain data, so it pickles to any worker)."""

    sample: int
    robot: str
    controller: str
    mode: str
    target_error_px: float
    seed: int
    duration: float = 20.0
    ee_frame: str | None = None
    lock: tuple | None = None
    features: tuple = field(default_factory=lambda: ((0.0, 0.0, 0.1),))


def make_specs(robot: str, controllers, mode: str, samples: int, max_error: float, seed: int,
               duration: float = 20.0, ee_frame=None, lock=None, features=None) -> list[SampleSpec]:
    """Seeded sample specifications; initial errors evenly spread on [0, max_error]."""
    rng = np.random.default_rng(seed)
    errors = rng.permutation(np.linspace(0.0, max_error, samples)) if samples > 1 else [max_error]
    feats = tuple(map(tuple, features)) if features is not None else ((0.0, 0.0, 0.1),)
    if robot == "paper_3dof" and features is None:
        feats = ((0.0, 0.0, 0.0),)
    specs = []
    for c in controllers:
        for i, e in enumerate(errors):
            specs.append(SampleSpec(i, robot, c, mode, float(e), int(seed * 100003 + i), duration,
                                    ee_frame, tuple(lock) if lock is not None else None, feats))
    return specs


def build_scenario(spec: SampleSpec):
    """The scenario of one sample (start configuration solved for the target error)."""
    rng = np.random.default_rng(spec.seed)
    if spec.robot == "paper_3dof":
        base = paper_scenario(mode="paper", duration=spec.duration)
    else:
        robot = load_robot(spec.robot, ee_frame=spec.ee_frame, lock=spec.lock,
                           features=np.array(spec.features))
        base = arm_scenario(robot, mode="paper", duration=spec.duration, seed=spec.seed)
    robot, camera, nominal = base.robot, base.camera, base.trajectory
    x_start = nominal(0.0)[0]
    q0, best = base.q0, None
    for _ in range(12):  # a reachable random direction
        u = rng.standard_normal(2)
        u /= np.linalg.norm(u)
        target = x_start + np.tile(u * spec.target_error_px, robot.n_features)
        q, resid = configuration_for_image(robot, camera, target, base.q0)
        if best is None or resid < best[1]:
            best = (q, resid)
        if resid < 0.5:
            break
    q0 = best[0]
    if spec.robot == "paper_3dof":
        return paper_scenario(q0=robot.angles(q0), mode=spec.mode, duration=spec.duration)
    return arm_scenario(robot, camera=camera, q0=q0, duration=spec.duration, mode=spec.mode,
                        seed=spec.seed, trajectory=nominal)


def family(spec: SampleSpec) -> tuple:
    """What samples of one batch share (:mod:`.batched`): arm, law, mode and duration."""
    return (spec.robot, spec.controller, spec.mode, spec.duration, spec.ee_frame, spec.lock,
            spec.features)


def blank_row(spec: SampleSpec) -> dict:
    """The CSV row of ``spec`` before it runs (NaN metrics, not converged, no status)."""
    nan = float("nan")
    return {"sample": spec.sample, "controller": spec.controller, "mode": spec.mode,
            "seed": spec.seed, "initial_error_px": nan, "rms_error_last_5s_px": nan,
            "rms_per_point_last_5s_px": nan,
            "final_error_px": nan, "max_error_px": nan, "min_sigma_Jstar_hat": nan,
            "converged": False, "status": "", "wall_time_s": 0.0}


def prepare(spec: SampleSpec) -> tuple:
    """``(scenario, law, sensors)`` of ``spec`` (ideal sensors)."""
    return build_scenario(spec), spec.controller, None


def fill_row(row: dict, spec: SampleSpec, scenario, res) -> None:
    """Write the run ``res`` of ``spec`` into its ``row``."""
    s = res.summary()
    per_point = s["rms_per_point_last_5s_px"]  # None when not finite
    row.update(initial_error_px=s["task_initial_error_px"],
               rms_error_last_5s_px=s["rms_error_last_5s_px"],
               rms_per_point_last_5s_px=float("nan") if per_point is None else per_point,
               final_error_px=s["final_error_px"],
               max_error_px=s["max_error_px"], min_sigma_Jstar_hat=s["min_sigma_Jstar_hat"],
               status=s["status"])
    # the simulator's status (ran to the end), not the summary's ok/degraded refinement:
    # success rates mean what they meant before issue 13
    # converged: the RMS per feature point of the last 5 s at or below 1 px (ideal sensors)
    row["converged"] = bool(res.status == "ok" and converged(s["rms_error_last_5s_px"], res.n_points))


def run_sample(spec: SampleSpec) -> dict:
    """Run one sample; never raises (a failure is a row with its status)."""
    row = blank_row(spec)
    t0 = time.perf_counter()
    try:
        sc, law, _ = prepare(spec)
        res = run(sc, law)
        raise_if_interrupted(res)
        fill_row(row, spec, sc, res)
    except Interrupted:
        raise
    except Exception as exc:  # a broken sample must not lose the sweep
        row["status"] = error_status(exc)
    return finish_row(row, t0)


def lost_sample(spec: SampleSpec, exc: BaseException) -> dict:
    """The row of a sample whose task was lost (its worker process crashed)."""
    row = blank_row(spec)
    row["status"] = error_status(exc)
    return finish_row(row, time.perf_counter())


def error_status(exc: BaseException) -> str:
    """The status of a row whose run raised ``exc`` (one line, at most 300 characters)."""
    return f"error: {type(exc).__name__}: {exc}".replace("\n", " ")[:300]


def finish_row(row: dict, t0: float) -> dict:
    """``row`` with its wall time since ``t0`` (``time.perf_counter()``) [s] and NaN for
    every None (CSV-ready)."""
    row["wall_time_s"] = time.perf_counter() - t0
    for k, v in row.items():
        if v is None:
            row[k] = float("nan")
    return row


def run_sweep(specs, workers: int | None = None, dask_address: str | None = None,
              progress: bool = True, batch: int = 1, engine: str = "exact", stop=None) -> list[dict]:
    """Run samples on local processes (default: all cores) or on a Dask cluster; ``batch``
    > 1: up to that many samples of one family per task, simulated together
    (:mod:`.batched`; plant ``engine`` "exact": the same rows, "pool": equal to rounding).
    ``stop``: ends the sweep early with the rows done (:func:`~.parallel.map_parallel`)."""
    total = len(specs)
    done = [0]

    def report(row):
        done[0] += 1
        if progress:
            print(f"\rsweep {done[0]}/{total}  last: {row['controller']} "
                  f"{row['initial_error_px']:.1f} px -> {row['status'][:40]}", end="",
                  file=sys.stderr, flush=True)

    if batch > 1:
        rows = map_batches(__name__, specs, batch, workers, dask_address, report, engine, stop)
    else:
        rows = map_parallel(run_sample, specs, workers, dask_address, report, lost_sample, stop)
    if progress:
        print(file=sys.stderr)
    rows.sort(key=lambda r: (r["controller"], r["sample"]))
    return rows


def write_csv(rows, path: str) -> str:
    """Write sweep rows to ``path`` with the columns :data:`CSV_COLUMNS` (errors in px,
    wall time in s); returns the path."""
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in CSV_COLUMNS})
    return path


def read_csv(path: str) -> list[dict]:
    """Read a sweep.csv back into rows (numbers as float/int, ``converged`` as bool)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k in ("initial_error_px", "rms_error_last_5s_px", "rms_per_point_last_5s_px",
                  "final_error_px", "max_error_px", "min_sigma_Jstar_hat", "wall_time_s"):
            if k in r:  # (a sweep.csv written before the per-point column has none)
                r[k] = float(r[k])
        r["sample"], r["seed"] = int(r["sample"]), int(r["seed"])
        r["converged"] = r["converged"] in ("True", "true", "1")
    return rows


def bin_edges(max_error: float, n: int = 4) -> tuple[float, ...]:
    """``n`` equal initial-error bins [px] on [0, max_error] (the last edge nudged up so that
    the largest sample falls in the last bin); shared by the console table and sweep.png."""
    top = max(float(max_error), 1e-9)
    edges = [top * i / n for i in range(n + 1)]
    edges[-1] *= 1.000001
    return tuple(edges)


def success_table(rows, bins=None) -> list[dict]:
    """Success rate per controller and initial-error bin (default: :func:`bin_edges` of the
    largest initial error in ``rows``, quarters: 0-25-50-75-100 px for a 100 px sweep)."""
    if bins is None:
        bins = bin_edges(_max_error(rows))
    out = []
    for c in sorted({r["controller"] for r in rows}):
        rs = [r for r in rows if r["controller"] == c]
        for lo, hi in zip(bins[:-1], bins[1:], strict=True):
            sel = [r for r in rs if lo <= r["initial_error_px"] < hi]
            if sel:
                out.append({"controller": c, "bin": f"{lo:.3g}-{hi:.3g} px", "n": len(sel),
                            "success": sum(r["converged"] for r in sel) / len(sel)})
        out.append({"controller": c, "bin": "all", "n": len(rs),
                    "success": sum(r["converged"] for r in rs) / max(len(rs), 1)})
    return out


def _max_error(rows) -> float:
    e = np.array([r["initial_error_px"] for r in rows], dtype=float)
    return float(np.nanmax(e)) if np.any(np.isfinite(e)) else 1.0


#: how each law is drawn in sweep.png (distinct markers and line styles, so that identical
#: success curves stay visible)
_STYLES = {"inverse-jacobian": ("o", "-"), "transpose-jacobian": ("s", "--"), "kinematic": ("^", ":")}


def build_sweep_figure(rows, title: str = "", bins=None):
    """The sweep.png figure, open: success rate per initial-error bin (the console table's
    bins, :func:`success_table`; bar label n per bin) and each sample's RMS error over the
    last 5 s per feature point [px], the quantity the 1 px mark judges (the stacked RMS / sqrt(N)
    of :mod:`visadapt.runtime.convergence`; failed or aborted samples drawn at 1e4 px and
    said in the legend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    edges = np.asarray(bins if bins is not None else bin_edges(_max_error(rows)), dtype=float)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.5, 3.9))
    ctrls = sorted({r["controller"] for r in rows})
    width = float(np.min(np.diff(edges)))
    for i, c in enumerate(ctrls):
        marker, ls = _STYLES.get(c, ("o", "-"))
        dodge = (i - 0.5 * (len(ctrls) - 1)) * 0.06 * width  # side by side, not on top
        rs = [r for r in rows if r["controller"] == c]
        e = np.array([r["initial_error_px"] for r in rs], dtype=float)
        ok = np.array([r["converged"] for r in rs])
        rate = [ok[(e >= lo) & (e < hi)].mean() if np.any((e >= lo) & (e < hi)) else np.nan
                for lo, hi in zip(edges[:-1], edges[1:], strict=True)]
        a1.plot(0.5 * (edges[:-1] + edges[1:]) + dodge, rate, marker=marker, ls=ls, ms=6,
                mfc="none", mew=1.4, label=f"{c} ({100 * ok.mean():.0f} % of {ok.size})")
        rms = np.array([r.get("rms_per_point_last_5s_px", r["rms_error_last_5s_px"]) for r in rs], dtype=float)
        failed = ~np.isfinite(rms)
        rms = np.where(failed, 1e4, np.clip(rms, 1e-3, 1e4))
        a2.semilogy(e, rms, marker=marker, ls="none", ms=5, mfc="none", alpha=0.8,
                    label=c + (f" ({failed.sum()} failed: at 1e4)" if failed.any() else ""))
    for x in edges[1:-1]:
        a1.axvline(x, color="0.8", lw=0.6)
    a1.set(xlabel="initial image error [px] (bins of the console table)", ylabel="success rate",
           ylim=(-0.05, 1.05), xlim=(edges[0], edges[-1]),
           title=f"{title} converged (RMS last 5 s per point <= {CONVERGED_PX:g} px)")
    a2.axhline(CONVERGED_PX, color="k", ls=":", lw=0.8, label=f"{CONVERGED_PX:g} px")
    a2.set(xlabel="initial image error [px]", ylabel="RMS error last 5 s per point [px]",
           ylim=(5e-4, 3e4), title=f"{title} final error")
    for a in (a1, a2):
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.tight_layout()
    return fig


def plot_sweep(rows, path: str, title: str = "", bins=None) -> str:
    """Write sweep.png (:func:`build_sweep_figure`) to ``path``; returns it."""
    import matplotlib.pyplot as plt

    fig = build_sweep_figure(rows, title, bins)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
