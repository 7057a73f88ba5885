"""Figures like the paper's Figs. 2-7, from saved or in-memory results (matplotlib, lazy).

Per controller (:func:`controller_figures`): image errors (Figs. 2, 5, ``errors.png``), true
vs estimated depth (Figs. 3, 6, ``depth.png``), torques (Figs. 4, 7, ``torques.png``; the
kinematic scheme has ``commands.png`` instead), the image-plane path (``image_path.png``) and
the parameter estimates against their true values (``estimates.png``), plus
:func:`comparison_figure` for several laws.

Conventions every figure keeps (``tests/test_figures.py`` checks them): every axis has a
label with its unit, every panel a legend, and no plotted sample lies outside the axes
unmarked. A torque axis is cut only when a short spike would flatten everything else (peak
above :data:`CLIP_FACTOR` x the 99.5th percentile); the cut samples are then drawn as
triangles on the axis edge and the legend gives the peak. Estimates are named after their
parameters and grouped by kind, unit and quantity (at most :data:`MAX_LINES_PER_PANEL` a
panel, one colour per joint or link: :mod:`visadapt.viz.estimates`), each true value dashed
in its estimate's colour. In robust mode the reference the law tracks is blended in from x(0)
(:class:`visadapt.runtime.trajectories.Blend`), so ``errors.png`` shows the task error (against the
task's desired trajectory, ``SimulationResult.x_d_task``) above the error to that reference,
and ``image_path.png`` and the comparison both.
matplotlib is imported only when a figure is made.
"""

from __future__ import annotations

import os

import numpy as np

from .estimates import MAX_LINES_PER_PANEL, estimates_figure, parameter_unit

__all__ = ["controller_figures", "build_controller_figures", "comparison_figure",
           "build_comparison_figure", "parameter_unit", "task_trajectory", "CLIP_FACTOR", "MAX_LINES_PER_PANEL"]

#: A torque axis is cut (and the cut marked) when the peak |τ| exceeds this many times the
#: 99.5th percentile of |τ|; otherwise every sample is shown.
CLIP_FACTOR = 3.0
#: gid of the markers drawn where samples were cut off an axis
CLIP_GID = "clipped"


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str) -> str:
    fig.savefig(path, dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return path


def _legend(ax, outside: bool = False, **kw):
    kw.setdefault("fontsize", 7)
    if outside:
        return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kw)
    return ax.legend(**kw)


def _torque_axis(ax, t, tau, labels):
    """Plot torques (T, n) [N m]; cut the axis only for a short spike, marking what is cut."""
    lines = [ax.plot(t, tau[:, j], lw=1.0, label=labels[j])[0] for j in range(tau.shape[1])]
    finite = np.abs(tau[np.isfinite(tau)])
    if finite.size == 0:
        return
    p995, peak = float(np.percentile(finite, 99.5)), float(finite.max())
    if not (p995 > 0 and peak > CLIP_FACTOR * p995):
        return
    lim = 1.3 * p995
    ax.set_ylim(-lim, lim)
    k, j = np.unravel_index(np.nanargmax(np.abs(np.where(np.isfinite(tau), tau, 0.0))), tau.shape)
    for jj, line in enumerate(lines):
        col = tau[:, jj]
        for sign, marker in ((1.0, "^"), (-1.0, "v")):
            out = np.isfinite(col) & (sign * col > lim)
            if np.any(out):
                ax.plot(t[out], np.full(out.sum(), sign * lim * 0.985), ls="none", marker=marker,
                        ms=5, color=line.get_color(), gid=CLIP_GID, clip_on=False)
    ax.plot([], [], ls="none", marker="^", color="0.3", gid=CLIP_GID,
            label=f"beyond the axis (peak |τ{j + 1}| = {peak:.1f} N m at t = {t[k]:.3f} s)")


def build_controller_figures(result, true_values: dict | None = None, title: str = "") -> dict:
    """The figures of one run, open (file name -> matplotlib Figure); the caller closes them.

    Args:
        result: :class:`visadapt.sim.SimulationResult` (image points [px], depths [m],
            torques [N m], joint-velocity commands [rad/s], estimates in their own units).
        true_values: optional {"a_z": ..., "a_zperp": ..., "a_d": ...} (the true parameters
            in the controller's coordinates, :func:`visadapt.experiments.scenarios.base.true_values`),
            drawn dashed in the colour of their estimate.
        title: prefix of every figure title (e.g. the controller name).

    Returns:
        {"errors.png", "depth.png", "torques.png" or "commands.png", "image_path.png",
        "estimates.png"} -> Figure.
    """
    plt = _plt()
    figs = {"errors.png": _errors_figure(plt, result, title),
            "depth.png": _depth_figure(plt, result, title)}
    figs.update(_commands_figure(plt, result, title))
    figs["image_path.png"] = _path_figure(plt, result, title)
    figs["estimates.png"] = estimates_figure(plt, result, true_values, title, _legend)
    return figs


def task_trajectory(result):
    """The task's desired image trajectory (T, 2N) [px] when it differs from the reference the
    law tracked (robust mode's blend from x(0)), else None (paper mode: they are one)."""
    task = getattr(result, "x_d_task", None)
    if task is None or np.shape(task) != np.shape(result.x_d):
        return None
    with np.errstate(invalid="ignore"):
        differs = np.abs(np.asarray(task, float) - result.x_d) > 1e-6
    return np.asarray(task, float) if np.any(differs) else None


def _blend_end(result, task) -> float | None:
    """The first time [s] from which the reference equals the task (the blend's end)."""
    with np.errstate(invalid="ignore"):
        apart = np.flatnonzero(np.any(np.abs(task - result.x_d) > 1e-6, axis=1))
    k = int(apart[-1]) + 1 if apart.size else 0
    return float(result.t[k]) if k < result.t.size else None


def _error_axis(ax, t, err, N, ylabel, title):
    """Image errors (T, 2N) [px]: per coordinate for N <= 4 points, per point's norm beyond."""
    if N <= 4:
        for i in range(err.shape[1]):
            ax.plot(t, err[:, i], lw=1.0,
                    label=f"Δx{i % 2 + 1}" + (f" (point {i // 2 + 1})" if N > 1 else ""))
    else:
        norms = np.linalg.norm(err.reshape(err.shape[0], N, 2), axis=2)
        for k in range(N):
            ax.plot(t, norms[:, k], lw=1.0, label=f"|Δx| (point {k + 1})")
    ax.set(ylabel=ylabel, title=title)
    ax.grid(alpha=0.3)


def _errors_figure(plt, result, title):
    """errors.png: x − x_d (Figs. 2, 5); in robust mode the task error above the error to
    the blended reference the law tracks."""
    t, N = result.t, result.z.shape[1]
    task = task_trajectory(result)
    ncol = 2 if 1 < N <= 4 else 1
    if task is None:
        fig, ax = plt.subplots(figsize=(6.4, 3.6))
        _error_axis(ax, t, result.x - result.x_d, N, "image error x − x_d [px]",
                    f"{title} image-space tracking errors")
        ax.set_xlabel("t [s]")
        _legend(ax, ncol=ncol)
        fig.tight_layout()
        return fig
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6.4, 6.0), sharex=True)
    _error_axis(top, t, result.x - task, N, "task error x − x_d,task [px]",
                f"{title} image error against the task's desired trajectory")
    _error_axis(bottom, t, result.x - result.x_d, N, "x − blended reference [px]",
                "against the reference the law tracks (blended in from x(0))")
    end = _blend_end(result, task)
    for ax in (top, bottom):
        if end is not None:
            ax.axvline(end, color="0.4", lw=0.8, ls=":", label=f"blend ends (t = {end:.2f} s)")
        _legend(ax, ncol=ncol)
    bottom.set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def _depth_figure(plt, result, title):
    t, N = result.t, result.z.shape[1]
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for k in range(N):
        sfx = f" (point {k + 1})" if N > 1 else ""
        line = ax.plot(t, result.z[:, k], lw=1.2, label="true depth z" + sfx)[0]
        ax.plot(t, result.z_hat[:, k], "--", lw=1.2, color=line.get_color() if N > 1 else None,
                label="estimated depth ẑ" + sfx)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set(xlabel="t [s]", ylabel="depth [m]", title=f"{title} true and estimated depths")
    ax.grid(alpha=0.3)
    _legend(ax)
    fig.tight_layout()
    return fig


def _commands_figure(plt, result, title) -> dict:
    """{"torques.png": ...} (Figs. 4, 7) or, for the kinematic scheme, {"commands.png": ...}."""
    t = result.t
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    if np.any(np.isfinite(result.tau)):
        n = result.tau.shape[1]
        _torque_axis(ax, t, result.tau, [f"τ{j + 1}" for j in range(n)])
        ax.set(xlabel="t [s]", ylabel="commanded torque [N m]", title=f"{title} control torques")
        name = "torques.png"
    else:
        n = result.dq_cmd.shape[1]
        for j in range(n):
            ax.plot(t, result.dq_cmd[:, j], lw=1.0, label=f"q̇r{j + 1}")
        ax.set(xlabel="t [s]", ylabel="joint velocity command [rad/s]",
               title=f"{title} joint velocity commands")
        name = "commands.png"
    ax.grid(alpha=0.3)
    _legend(ax, outside=n > 4)
    fig.tight_layout()
    return {name: fig}


def _path_figure(plt, result, title):
    """image_path.png: the desired path (the task's), the actual one, their starts; in robust
    mode also the blended reference."""
    task = task_trajectory(result)
    desired = result.x_d if task is None else task
    fig, ax = plt.subplots(figsize=(5.2, 4.8))
    for k in range(result.z.shape[1]):
        first = k == 0
        u, v = 2 * k, 2 * k + 1
        ax.plot(desired[:, u], desired[:, v], "k--", lw=1.0, label="desired x_d" if first else None)
        if task is not None:
            ax.plot(result.x_d[:, u], result.x_d[:, v], ":", lw=1.2, color="0.5",
                    label="blended reference (robust mode)" if first else None)
        ax.plot(result.x[:, u], result.x[:, v], lw=1.2, color="C0",
                label="actual x" if first else None)
        ax.plot(result.x[0, u], result.x[0, v], "o", ms=5, color="C3",
                label="start x(0)" if first else None)
        ax.plot(desired[0, u], desired[0, v], "x", ms=6, color="k",
                label="desired start x_d(0)" if first else None)
    ax.set(xlabel="u [px]", ylabel="v [px]", title=f"{title} image-plane path")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    _legend(ax, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2)  # off the path
    fig.tight_layout()
    return fig


def controller_figures(result, folder: str, true_values: dict | None = None,
                       title: str = "") -> list[str]:
    """Write the figures of :func:`build_controller_figures` into ``folder`` (created).

    Returns:
        The paths written.
    """
    os.makedirs(folder, exist_ok=True)
    figs = build_controller_figures(result, true_values, title)
    return [_save(fig, os.path.join(folder, name)) for name, fig in figs.items()]


def build_comparison_figure(results: dict):
    """Image-error norm |Δx| [px] of several controllers ({name: result}) on one log-scale
    plot, open; values below 1e-6 px are drawn at 1e-6 px (said in the axis label). In
    robust mode the task error is solid, the error to the blended reference dashed."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    robust = False
    for name, res in results.items():
        task = task_trajectory(res)
        norm = res.error_norm if task is None else np.linalg.norm(res.x - task, axis=1)
        line = ax.semilogy(res.t, np.maximum(norm, 1e-6), lw=1.0,
                           label=name if task is None else f"{name}: task error")[0]
        if task is not None:
            robust = True
            ax.semilogy(res.t, np.maximum(res.error_norm, 1e-6), lw=0.8, ls="--",
                        color=line.get_color(), label=f"{name}: vs blended reference")
    ax.axhline(1.0, color="k", lw=0.5, ls=":", label="1 px")
    if robust:
        fig.set_size_inches(7.4, 4.0)
    ax.set(xlabel="t [s]", ylabel="|Δx| [px] (floor 1e-6)", title="image error norm")
    ax.grid(alpha=0.3, which="both")
    _legend(ax)
    fig.tight_layout()
    return fig


def comparison_figure(results: dict, path: str) -> str:
    """Write :func:`build_comparison_figure` to ``path``; returns it."""
    return _save(build_comparison_figure(results), path)
