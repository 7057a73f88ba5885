"""The comparison's outputs: compare.csv, table.md, settings.json and three figures."""

from __future__ import annotations

import csv
import json
import os

import numpy as np

from ...viz.plots import task_trajectory
from .harness import CSV_COLUMNS, SETTLED_PX, fmt, success_rates

TABLE_HEAD = ("method", "final px", "RMS last 5 s px", "max px", "peak torque N m",
              f"settling (<{SETTLED_PX:g} px) s", "success", "step us", "min z^ m", "status")


def write_csv(rows, path: str) -> str:
    """One row per (sample, method); sample -1 is the nominal case."""
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in CSV_COLUMNS})
    return path


def table(nominal_rows, sample_rows=()) -> str:
    """Markdown table: the nominal run's metrics and the success rate over the samples
    (the nominal run alone when there are none)."""
    rates = success_rates(sample_rows) if sample_rows else {}
    counts: dict[str, int] = {}
    for r in sample_rows:
        counts[r["method"]] = counts.get(r["method"], 0) + 1
    lines = ["| " + " | ".join(TABLE_HEAD) + " |", "|" + "---|" * len(TABLE_HEAD)]
    for r in nominal_rows:
        name = r["method"]
        if name in rates:
            succ = f"{100 * rates[name]:.0f} % ({round(rates[name] * counts[name])}/{counts[name]})"
        else:
            succ = "yes" if r["success"] else "no"
        status = str(r["status"])
        status = status if len(status) <= 48 else status[:45] + "..."
        vals = (name, fmt(r["final_error_px"], ".3f"), fmt(r["rms_error_last_5s_px"], ".3f"),
                fmt(r["max_error_px"], ".2f"), fmt(r["peak_torque_Nm"], ".1f"),
                fmt(r["settling_time_s"], ".2f"), succ, fmt(r["step_cost_us"], ".1f"),
                fmt(r["min_z_hat_m"], ".2f"), status)
        lines.append("| " + " | ".join(vals) + " |")
    return "\n".join(lines)


def write_settings(settings: dict, path: str) -> str:
    """Write ``settings.json``: the scenario, every method's gains and assumptions, the machine and
    the command (atomically)."""
    def default(o):
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        return str(o)

    with open(path, "w") as fh:
        json.dump(settings, fh, indent=2, default=default)
    return path


def figures(results: dict, out: str) -> list[str]:
    """errors.png (|Delta x| vs t, all methods; in robust mode against the task's desired
    trajectory, :func:`visadapt.viz.plots.task_trajectory`), depth.png (z^ vs the true z of the first
    point), torques.png (|tau|_inf vs t of the torque methods); returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    paths = []
    style = _styles(list(results))
    fig, ax = plt.subplots(figsize=(9, 5))
    blended = False
    for name, res in results.items():
        task = task_trajectory(res)
        norm = res.error_norm if task is None else np.linalg.norm(res.x - task, axis=1)
        blended |= task is not None
        ax.semilogy(res.t, np.maximum(norm, 1e-4), label=name, **style[name])
    ax.axhline(SETTLED_PX, color="k", ls=":", lw=0.8)
    ax.set(xlabel="t [s]", ylabel="|Δx| [px]" + (" against the task's x_d" if blended else ""),
           title="image error" + (" (robust mode: the task error, not the error to the blended "
                                  "reference)" if blended else ""))
    _legend(ax)
    paths.append(_save(fig, out, "errors.png"))

    fig, ax = plt.subplots(figsize=(9, 5))
    first = next(iter(results.values()), None)
    if first is not None:
        ax.plot(first.t, first.z[:, 0], "k", lw=2, label="true z")
    for name, res in results.items():
        if np.any(np.isfinite(res.z_hat)):
            ax.plot(res.t, res.z_hat[:, 0], label=name, **style[name])
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set(xlabel="t [s]", ylabel="depth of point 1 [m]", title="estimated depth vs the true one")
    _legend(ax)
    paths.append(_save(fig, out, "depth.png"))

    fig, ax = plt.subplots(figsize=(9, 5))
    for name, res in results.items():
        if np.any(np.isfinite(res.tau)):
            peak = np.max(np.where(np.isfinite(res.tau), np.abs(res.tau), -np.inf), axis=1)
            ax.semilogy(res.t, np.where(np.isfinite(peak), np.maximum(peak, 1e-3), np.nan),
                        label=name, **style[name])
    ax.set(xlabel="t [s]", ylabel="max_i |τ_i| [N m]", title="joint torques (torque methods)")
    _legend(ax)
    paths.append(_save(fig, out, "torques.png"))
    return paths


def _save(fig, out, name):
    import matplotlib.pyplot as plt

    path = os.path.join(out, name)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _styles(names) -> dict:
    """Distinct colours (tab20), solid lines for the paper's three laws, dashed otherwise."""
    import matplotlib

    cmap = matplotlib.colormaps["tab20"]
    paper = ("inverse-jacobian", "transpose-jacobian", "kinematic")
    return {n: dict(color=cmap(i % 20), lw=1.6 if n in paper else 1.0,
                    ls="-" if n in paper else ("--" if i < 20 else ":"))
            for i, n in enumerate(names)}


def _legend(ax):
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, ncol=2)
