"""Figures like the paper's Figs. 2-7, from saved or in-memory results (matplotlib, lazy).

Per controller: image errors (Figs. 2, 5), true vs estimated depth (Figs. 3, 6), torques
(Figs. 4, 7), plus the image-plane path and the estimates against their true values.
"""

from __future__ import annotations

import os

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def controller_figures(result, folder: str, true_values: dict | None = None,
                       title: str = "") -> list[str]:
    """Write errors.png, depth.png, torques.png (torque laws), image_path.png, estimates.png.

    Args:
        result: :class:`visadapt.simulation.SimulationResult`.
        folder: output folder (created).
        true_values: optional {"a_z": ..., "a_zperp": ..., "a_d": ...} drawn as dashed lines.
        title: prefix for the figure titles (e.g. the controller name).
    """
    plt = _plt()
    os.makedirs(folder, exist_ok=True)
    t = result.t
    err = result.x - result.x_d
    N = result.z.shape[1]
    paths = []

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for i in range(err.shape[1]):
        ax.plot(t, err[:, i], lw=1.0, label=f"Δx{i % 2 + 1}" + (f" (point {i // 2 + 1})" if N > 1 else ""))
    ax.set(xlabel="t [s]", ylabel="image error [px]", title=f"{title} image-space tracking errors")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    paths.append(_save(fig, os.path.join(folder, "errors.png")))

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for k in range(N):
        ax.plot(t, result.z[:, k], lw=1.2, label="actual z" + (f" {k + 1}" if N > 1 else ""))
        ax.plot(t, result.z_hat[:, k], "--", lw=1.2, label="estimated ẑ" + (f" {k + 1}" if N > 1 else ""))
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set(xlabel="t [s]", ylabel="depth [m]", title=f"{title} actual and estimated depths")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    paths.append(_save(fig, os.path.join(folder, "depth.png")))

    if np.any(np.isfinite(result.tau)):
        fig, ax = plt.subplots(figsize=(6.4, 3.6))
        for j in range(result.tau.shape[1]):
            ax.plot(t, result.tau[:, j], lw=1.0, label=f"τ{j + 1}")
        ax.set(xlabel="t [s]", ylabel="torque [N m]", title=f"{title} control torques")
        peak = np.nanpercentile(np.abs(result.tau), 99.5)
        if np.isfinite(peak) and peak > 0:
            ax.set_ylim(-1.3 * peak, 1.3 * peak)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=min(4, result.tau.shape[1]))
        paths.append(_save(fig, os.path.join(folder, "torques.png")))
    else:
        fig, ax = plt.subplots(figsize=(6.4, 3.6))
        for j in range(result.dq_cmd.shape[1]):
            ax.plot(t, result.dq_cmd[:, j], lw=1.0, label=f"q̇r{j + 1}")
        ax.set(xlabel="t [s]", ylabel="joint velocity command [rad/s]",
               title=f"{title} joint velocity commands")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        paths.append(_save(fig, os.path.join(folder, "commands.png")))

    fig, ax = plt.subplots(figsize=(4.8, 4.8))
    for k in range(N):
        ax.plot(result.x_d[:, 2 * k], result.x_d[:, 2 * k + 1], "k--", lw=1.0,
                label="desired" if k == 0 else None)
        ax.plot(result.x[:, 2 * k], result.x[:, 2 * k + 1], lw=1.2, label="actual" if k == 0 else None)
        ax.plot(result.x[0, 2 * k], result.x[0, 2 * k + 1], "o", ms=4)
    ax.set(xlabel="u [px]", ylabel="v [px]", title=f"{title} image-plane path")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    paths.append(_save(fig, os.path.join(folder, "image_path.png")))

    groups = [("a_z_hat", "a_z", "â_z"), ("a_zperp_hat", "a_zperp", "â_z⊥"), ("a_d_hat", "a_d", "â_d")]
    groups = [g for g in groups if getattr(result, g[0]).size and np.any(np.isfinite(getattr(result, g[0])))]
    fig, axes = plt.subplots(len(groups), 1, figsize=(6.4, 2.4 * len(groups)), sharex=True, squeeze=False)
    for ax, (attr, key, label) in zip(axes[:, 0], groups, strict=True):
        est = getattr(result, attr)
        lines = ax.plot(t, est, lw=1.0)
        if true_values is not None and key in true_values and true_values[key] is not None:
            for line, v in zip(lines, np.asarray(true_values[key]).ravel(), strict=False):
                ax.axhline(v, color=line.get_color(), ls="--", lw=0.8)
        ax.set(ylabel=label)
        ax.grid(alpha=0.3)
    axes[0, 0].set_title(f"{title} estimates (dashed: true values)")
    axes[-1, 0].set_xlabel("t [s]")
    paths.append(_save(fig, os.path.join(folder, "estimates.png")))
    return paths


def comparison_figure(results: dict, path: str) -> str:
    """Image-error norm of several controllers on one log-scale plot."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for name, res in results.items():
        ax.semilogy(res.t, np.maximum(res.error_norm, 1e-6), lw=1.0, label=name)
    ax.axhline(1.0, color="k", lw=0.5, ls=":")
    ax.set(xlabel="t [s]", ylabel="|Δx| [px]", title="image error norm")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return _save(fig, path)
