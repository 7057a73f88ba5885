"""The parameter-estimates figure (``estimates.png``): estimates grouped so that a panel holds
at most :data:`MAX_LINES_PER_PANEL` curves of one unit, one colour per joint or link.

A parameter's name tells its *quantity* and its *group*: ``"panda_link3.Izz"`` is the
quantity ``Izz`` of the group ``panda_link3``; ``"H[0,1]*panda_joint3.y"`` the quantity
``H[0,1]`` of the group ``panda_joint3.y`` (a translation of the kinematic chain). A panel
shows one quantity (or several, when they fit) across the groups, each group in its own
colour, the same colour in every panel (the image parameters share one colour key, the
dynamic parameters another: link k in the colour of joint k's torque). A name without that
structure (the paper's ``a1``, ``l2``) is its own group. Each true value is dashed in its
estimate's colour. matplotlib is imported by the caller (:mod:`visadapt.viz.plots`).
"""

from __future__ import annotations

import re

import numpy as np

__all__ = ["parameter_unit", "estimate_panels", "estimates_figure", "MAX_LINES_PER_PANEL"]

#: At most this many estimates share a panel (each with its own colour and legend entry).
MAX_LINES_PER_PANEL = 8

#: units of the paper arm's dynamic parameters a1..a8 (visadapt.experiments.scenarios.paper_dynamics)
_PAPER_AD_UNITS = {f"a{i}": "kg m²" for i in range(1, 7)} | {"a7": "N m", "a8": "N m"}
#: (attribute of the result, key of the true values, panel label, metadata key of the names)
_KINDS = (("a_z_hat", "a_z", "â_z (depth)", "names_z"),
          ("a_zperp_hat", "a_zperp", "â_z⊥ (image)", "names_perp"),
          ("a_d_hat", "a_d", "â_d (dynamics)", "names_d"))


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


def _quantity_group(key: str, name: str) -> tuple[str | None, str]:
    """(quantity, group) of a parameter name; quantity None when the name has no structure."""
    if key == "a_d":
        body, dot, leaf = name.rpartition(".")
        return (leaf, body) if dot and body else (None, name)
    coeff, star, translation = name.partition("*")
    return (coeff, translation) if star and translation else (None, name)


def _pack(blocks):
    """Panels of whole blocks (lists of (index, group)): at most MAX_LINES_PER_PANEL curves
    and no group twice in a panel; a block too large for one panel is cut into equal parts."""
    panels, cur = [], []
    for block in blocks:
        size = -(-len(block) // -(-len(block) // MAX_LINES_PER_PANEL))  # equal parts
        for c in range(0, len(block), size):
            part = block[c:c + size]
            groups = {g for _, g in cur}
            if cur and (len(cur) + len(part) > MAX_LINES_PER_PANEL
                        or groups & {g for _, g in part}):
                panels.append(cur)
                cur = []
            cur = cur + part
    if cur:
        panels.append(cur)
    return panels


def _true(true_values, key, k):
    if true_values is None or true_values.get(key) is None:
        return None
    true = np.asarray(true_values[key], dtype=float).ravel()
    return true if true.size == k else None


def estimate_panels(result, true_values) -> list[dict]:
    """The panels of the estimates figure, in order.

    Returns:
        One dict per panel: ``label`` (the kind, e.g. "â_d (dynamics)"), ``unit``,
        ``title`` (the quantities shown), ``names``, ``groups`` (one per curve),
        ``family`` ("image" or "dynamics": the colour key), ``est`` (T, k) in the unit,
        ``true`` (k,) or None.
    """
    meta = result.metadata or {}
    panels = []
    for attr, key, label, names_key in _KINDS:
        est = np.asarray(getattr(result, attr), dtype=float)
        if est.ndim != 2 or est.shape[1] == 0 or not np.any(np.isfinite(est)):
            continue
        k = est.shape[1]
        names = meta.get(names_key)
        names = list(names) if names is not None and len(names) == k else [f"{key}[{i}]" for i in range(k)]
        true = _true(true_values, key, k)
        parsed = [_quantity_group(key, n) for n in names]
        units = [parameter_unit(key, n) for n in names]
        for unit in dict.fromkeys(units):  # first-seen order
            blocks: dict = {}
            for i in (i for i in range(k) if units[i] == unit):
                quantity, group = parsed[i]
                blocks.setdefault(quantity if quantity is not None else ("", i), []).append((i, group))
            for panel in _pack(list(blocks.values())):
                idx = [i for i, _ in panel]
                quantities = dict.fromkeys(parsed[i][0] or names[i] for i in idx)
                each = " of each link" if key == "a_d" else " × each translation"
                structured = {parsed[i][0] for i in idx} - {None}
                title = "; ".join(q + (each if q in structured else "") for q in quantities)
                title = title if structured else ""  # unstructured names: the legend says it
                panels.append(dict(label=label, unit=unit, title=title,
                                   names=[names[i] for i in idx],
                                   groups=[g for _, g in panel],
                                   family="dynamics" if key == "a_d" else "image",
                                   est=est[:, idx], true=None if true is None else true[idx]))
    return panels


def _colour_keys(plt, panels) -> dict:
    """(family, group) -> colour: one colour per group, in first-seen order per family
    (tab10 for up to 10 groups: link k in the colour of joint k, C(k-1))."""
    keys: dict = {}
    for family in ("image", "dynamics"):
        groups = list(dict.fromkeys(g for p in panels if p["family"] == family for g in p["groups"]))
        n = len(groups)
        colours = [*plt.get_cmap("tab10").colors, *plt.get_cmap("Dark2").colors,
                   *plt.get_cmap("Set1").colors]  # saturated colours, tab10's first
        if n > len(colours):
            colours = [plt.get_cmap("hsv")(i / n) for i in range(n)]
        keys.update({(family, g): colours[i] for i, g in enumerate(groups)})
    return keys


def estimates_figure(plt, result, true_values, title: str, legend):
    """The estimates figure, open (``legend(ax, outside, **kw)`` draws a panel's legend)."""
    t = result.t
    panels = estimate_panels(result, true_values)
    if not panels:
        fig, ax = plt.subplots(figsize=(6.4, 2.0))
        ax.text(0.5, 0.5, "no estimates recorded", ha="center", va="center")
        ax.set_axis_off()
        return fig
    ncol = 2 if len(panels) > 4 else 1
    nrow = -(-len(panels) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(7.8 * ncol, 2.3 * nrow + 0.8), squeeze=False,
                             sharex=True, layout="constrained")  # room for suptitle, legends
    colour = _colour_keys(plt, panels)
    for ax, p in zip(axes.ravel(order="F"), panels, strict=False):
        for i, name in enumerate(p["names"]):
            c = colour[(p["family"], p["groups"][i])]
            ax.plot(t, p["est"][:, i], lw=1.0, color=c, label=name)
            if p["true"] is not None and np.isfinite(p["true"][i]):
                ax.plot([t[0], t[-1]], [p["true"][i], p["true"][i]], "--", lw=0.8, color=c)
        ax.set_ylabel(f"{p['label']} [{p['unit']}]" if p["unit"] else p["label"], fontsize=8)
        ax.set_title(p["title"], fontsize=8, loc="left")
        ax.grid(alpha=0.3)
        if p["true"] is not None:
            ax.plot([], [], "k--", lw=0.8, label="true value (dashed)")
        legend(ax, outside=True, fontsize=6)
    for ax in axes.ravel(order="F")[len(panels):]:
        ax.set_axis_off()
    for col in range(ncol):  # the lowest panel of each column (above an empty cell or not)
        used = min(nrow, len(panels) - col * nrow)
        axes[used - 1, col].xaxis.set_tick_params(labelbottom=True)
        axes[used - 1, col].set_xlabel("t [s]")
    fig.suptitle(f"{title} parameter estimates (solid) and true values (dashed, same colour)\n"
                 "only the image error must converge; the estimates need not reach the true "
                 "values", fontsize=9)
    return fig
