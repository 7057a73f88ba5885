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
parameters and grouped by kind and unit, each true value dashed in its estimate's colour.
matplotlib is imported only when a figure is made.
"""

from __future__ import annotations

import os
import re

import numpy as np

__all__ = ["controller_figures", "build_controller_figures", "comparison_figure",
           "build_comparison_figure", "parameter_unit", "CLIP_FACTOR", "MAX_LINES_PER_PANEL"]

#: A torque axis is cut (and the cut marked) when the peak |τ| exceeds this many times the
#: 99.5th percentile of |τ|; otherwise every sample is shown.
CLIP_FACTOR = 3.0
#: At most this many estimates share a panel (each with its own colour and legend entry).
MAX_LINES_PER_PANEL = 10
#: gid of the markers drawn where samples were cut off an axis
CLIP_GID = "clipped"

#: units of the paper arm's dynamic parameters a1..a8 (visadapt.scenarios.paper_dynamics)
_PAPER_AD_UNITS = {f"a{i}": "kg m²" for i in range(1, 7)} | {"a7": "N m", "a8": "N m"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str) -> str:
    fig.savefig(path, dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return path


def parameter_unit(group: str, name: str) -> str:
    """Unit of one estimated parameter, from its group and name.

    Args:
        group: "a_z" (depth parameters: products of H's third row with translations, or H[2,3],
            all in m), "a_zperp" (image parameters: H's first two rows, in px, times
            translations [m]: px m) or "a_d" (dynamic parameters).
        name: the parameter's name (``ImageRegressor.names_z`` / ``names_perp``,
            ``DynamicRegressor.names``): ``"<body>.I.."`` is an inertia [kg m²],
            ``"<body>.m[xyz]"`` a first moment [kg m], ``"<body>.m"`` a mass [kg]; the paper's
            a1..a6 are inertias [kg m²], a7 and a8 gravity torques [N m].

    Returns:
        The unit as text ("m", "px m", "kg m²", "kg m", "kg", "N m"), or "" when unknown.
    """
    if group == "a_z":
        return "m"
    if group == "a_zperp":
        return "px m"
    if name in _PAPER_AD_UNITS:
        return _PAPER_AD_UNITS[name]
    leaf = re.sub(r"\[g\]$", "", name).rsplit(".", 1)[-1]
    if leaf.startswith("I"):
        return "kg m²"
    if leaf in ("mx", "my", "mz"):
        return "kg m"
    if leaf == "m":
        return "kg"
    return ""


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


def _estimate_panels(result, true_values):
    """(group label, unit, names, estimates (T, k), true values (k,) or None) per panel."""
    meta = result.metadata or {}
    groups = [("a_z_hat", "a_z", "â_z (depth)", meta.get("names_z")),
              ("a_zperp_hat", "a_zperp", "â_z⊥ (image)", meta.get("names_perp")),
              ("a_d_hat", "a_d", "â_d (dynamics)", meta.get("names_d"))]
    panels = []
    for attr, key, label, names in groups:
        est = np.asarray(getattr(result, attr), dtype=float)
        if est.ndim != 2 or est.shape[1] == 0 or not np.any(np.isfinite(est)):
            continue
        k = est.shape[1]
        names = list(names) if names is not None and len(names) == k else [f"{key}[{i}]" for i in range(k)]
        true = None
        if true_values is not None and true_values.get(key) is not None:
            true = np.asarray(true_values[key], dtype=float).ravel()
            true = true if true.size == k else None
        units = [parameter_unit(key, n) for n in names]
        for unit in dict.fromkeys(units):  # first-seen order
            idx = [i for i in range(k) if units[i] == unit]
            for c in range(0, len(idx), MAX_LINES_PER_PANEL):
                sel = idx[c:c + MAX_LINES_PER_PANEL]
                panels.append((label, unit, [names[i] for i in sel], est[:, sel],
                               None if true is None else true[sel]))
    return panels


def _estimates_figure(plt, result, true_values, title):
    t = result.t
    panels = _estimate_panels(result, true_values)
    if not panels:
        fig, ax = plt.subplots(figsize=(6.4, 2.0))
        ax.text(0.5, 0.5, "no estimates recorded", ha="center", va="center")
        ax.set_axis_off()
        return fig
    ncol = 2 if len(panels) > 4 else 1
    nrow = -(-len(panels) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(7.8 * ncol, 2.3 * nrow + 0.6), squeeze=False,
                             sharex=True)
    colors = plt.get_cmap("tab10").colors
    for ax, (label, unit, names, est, true) in zip(axes.ravel(order="F"), panels, strict=False):
        for i, name in enumerate(names):
            c = colors[i % len(colors)]
            ax.plot(t, est[:, i], lw=1.0, color=c, label=name)
            if true is not None and np.isfinite(true[i]):
                ax.plot([t[0], t[-1]], [true[i], true[i]], "--", lw=0.8, color=c)
        ax.set_ylabel(f"{label} [{unit}]" if unit else label, fontsize=8)
        ax.grid(alpha=0.3)
        if true is not None:
            ax.plot([], [], "k--", lw=0.8, label="true value (dashed)")
        _legend(ax, outside=True, fontsize=6)
    for ax in axes.ravel()[len(panels):]:
        ax.set_axis_off()
    for ax in axes[-1, :]:
        ax.set_xlabel("t [s]")
    if ncol == 2 and len(panels) % 2:  # the last left-column axis is above an empty cell
        axes[nrow - 1, 0].xaxis.set_tick_params(labelbottom=True)
    fig.suptitle(f"{title} parameter estimates (solid) and true values (dashed, same colour)\n"
                 "only the image error must converge; the estimates need not reach the true "
                 "values", fontsize=9)
    fig.tight_layout()
    return fig


def build_controller_figures(result, true_values: dict | None = None, title: str = "") -> dict:
    """The figures of one run, open (file name -> matplotlib Figure); the caller closes them.

    Args:
        result: :class:`visadapt.simulation.SimulationResult` (image points [px], depths [m],
            torques [N m], joint-velocity commands [rad/s], estimates in their own units).
        true_values: optional {"a_z": ..., "a_zperp": ..., "a_d": ...} (the true parameters
            in the controller's coordinates, :func:`visadapt.scenarios.base.true_values`),
            drawn dashed in the colour of their estimate.
        title: prefix of every figure title (e.g. the controller name).

    Returns:
        {"errors.png", "depth.png", "torques.png" or "commands.png", "image_path.png",
        "estimates.png"} -> Figure.
    """
    plt = _plt()
    t = result.t
    err = result.x - result.x_d
    N = result.z.shape[1]
    figs = {}

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for i in range(err.shape[1]):
        ax.plot(t, err[:, i], lw=1.0, label=f"Δx{i % 2 + 1}" + (f" (point {i // 2 + 1})" if N > 1 else ""))
    ax.set(xlabel="t [s]", ylabel="image error x − x_d [px]", title=f"{title} image-space tracking errors")
    ax.grid(alpha=0.3)
    _legend(ax, ncol=2 if N > 1 else 1)
    fig.tight_layout()
    figs["errors.png"] = fig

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
    figs["depth.png"] = fig

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    if np.any(np.isfinite(result.tau)):
        n = result.tau.shape[1]
        _torque_axis(ax, t, result.tau, [f"τ{j + 1}" for j in range(n)])
        ax.set(xlabel="t [s]", ylabel="commanded torque [N m]", title=f"{title} control torques")
        ax.grid(alpha=0.3)
        _legend(ax, outside=n > 4)
        name = "torques.png"
    else:
        n = result.dq_cmd.shape[1]
        for j in range(n):
            ax.plot(t, result.dq_cmd[:, j], lw=1.0, label=f"q̇r{j + 1}")
        ax.set(xlabel="t [s]", ylabel="joint velocity command [rad/s]",
               title=f"{title} joint velocity commands")
        ax.grid(alpha=0.3)
        _legend(ax, outside=n > 4)
        name = "commands.png"
    fig.tight_layout()
    figs[name] = fig

    fig, ax = plt.subplots(figsize=(5.2, 4.8))
    for k in range(N):
        first = k == 0
        ax.plot(result.x_d[:, 2 * k], result.x_d[:, 2 * k + 1], "k--", lw=1.0,
                label="desired x_d" if first else None)
        ax.plot(result.x[:, 2 * k], result.x[:, 2 * k + 1], lw=1.2, color="C0",
                label="actual x" if first else None)
        ax.plot(result.x[0, 2 * k], result.x[0, 2 * k + 1], "o", ms=5, color="C3",
                label="start x(0)" if first else None)
        ax.plot(result.x_d[0, 2 * k], result.x_d[0, 2 * k + 1], "x", ms=6, color="k",
                label="desired start x_d(0)" if first else None)
    ax.set(xlabel="u [px]", ylabel="v [px]", title=f"{title} image-plane path")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    _legend(ax)
    fig.tight_layout()
    figs["image_path.png"] = fig

    figs["estimates.png"] = _estimates_figure(plt, result, true_values, title)
    return figs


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
    plot, open; values below 1e-6 px are drawn at 1e-6 px (said in the axis label)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for name, res in results.items():
        ax.semilogy(res.t, np.maximum(res.error_norm, 1e-6), lw=1.0, label=name)
    ax.axhline(1.0, color="k", lw=0.5, ls=":", label="1 px")
    ax.set(xlabel="t [s]", ylabel="|Δx| [px] (floor 1e-6)", title="image error norm")
    ax.grid(alpha=0.3, which="both")
    _legend(ax)
    fig.tight_layout()
    return fig


def comparison_figure(results: dict, path: str) -> str:
    """Write :func:`build_comparison_figure` to ``path``; returns it."""
    return _save(build_comparison_figure(results), path)
