"""Every figure of ``visadapt paper`` and ``visadapt run --robot panda`` is readable: axis
labels with units, a legend on every panel, estimates named and matched to their true values,
and no plotted sample outside the axes unless the cut is marked."""

from __future__ import annotations

import re

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from visadapt import plots  # noqa: E402
from visadapt.robot import load_robot  # noqa: E402
from visadapt.scenarios.base import run, true_values  # noqa: E402
from visadapt.scenarios.generic import arm_scenario  # noqa: E402
from visadapt.scenarios.paper import paper_scenario  # noqa: E402
from visadapt.sweep import build_sweep_figure, success_table  # noqa: E402

LAWS = ("inverse-jacobian", "transpose-jacobian", "kinematic")
UNIT = re.compile(r"\[[^\]]+\]")


def _figures(scenario, label):
    results = {law: run(scenario, law) for law in LAWS}
    figs = {}
    for law, res in results.items():
        for name, fig in plots.build_controller_figures(res, true_values(scenario),
                                                        title=f"{label} {law}:").items():
            figs[f"{label}/{law}/{name}"] = (fig, res)
    figs[f"{label}/comparison.png"] = (plots.build_comparison_figure(results), None)
    return figs


@pytest.fixture
def paper_figures():
    figs = _figures(paper_scenario(), "paper")  # exactly `visadapt paper` (30 s, paper mode)
    yield figs
    plt.close("all")


@pytest.fixture
def panda_figures():
    figs = _figures(arm_scenario(load_robot("panda", features=[[0.0, 0.0, 0.1]]), duration=20.0),
                    "panda")  # exactly `visadapt run --robot panda`
    yield figs
    plt.close("all")


def _axes(fig):
    return [ax for ax in fig.axes if ax.axison]


def _outside_unmarked(ax) -> list[str]:
    """Lines with samples outside the axes that no clip marker (gid 'clipped') accounts for."""
    box = ax.bbox  # (the figure is drawn: layout final)
    marked_x = set()
    for line in ax.get_lines():
        if line.get_gid() == plots.CLIP_GID:
            marked_x.update(np.round(np.asarray(line.get_xdata(), dtype=float), 9))
    bad = []
    for line in ax.get_lines():
        if line.get_gid() == plots.CLIP_GID:
            continue
        xy = np.column_stack([np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)])
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        if xy.size == 0:
            continue
        px = line.get_transform().transform(xy)
        inside = ((px[:, 0] >= box.x0 - 1) & (px[:, 0] <= box.x1 + 1)
                  & (px[:, 1] >= box.y0 - 1) & (px[:, 1] <= box.y1 + 1))
        if not np.all(inside):
            out_x = set(np.round(xy[~inside, 0], 9))
            if not out_x <= marked_x:
                bad.append(f"{line.get_label()}: {len(out_x - marked_x)} samples outside, unmarked")
    return bad


def _check_readable(name, fig):
    fig.canvas.draw()
    axes = _axes(fig)
    assert axes, name
    for ax in axes:
        where = f"{name} [{ax.get_ylabel()!r}]"
        xlabels = [a.get_xlabel() for a in ax.get_shared_x_axes().get_siblings(ax)]  # sharex
        assert any(UNIT.search(x) for x in xlabels), f"{where}: x label without unit"
        assert UNIT.search(ax.get_ylabel()), f"{where}: y label without unit"
        legend = ax.get_legend()
        assert legend is not None and legend.get_texts(), f"{where}: no legend"
        assert all(t.get_text() and not t.get_text().startswith("_") for t in legend.get_texts())
        assert _outside_unmarked(ax) == [], where


def _check_estimates(name, fig, res, expected_names):
    """Every estimate is a named legend entry; its true value is dashed in the same colour."""
    seen = []
    for ax in _axes(fig):
        lines = [ln for ln in ax.get_lines() if np.asarray(ln.get_xdata()).size]
        solid = [ln for ln in lines if ln.get_linestyle() == "-"]
        dashed = [ln for ln in lines if ln.get_linestyle() == "--"]
        colours = [matplotlib.colors.to_hex(ln.get_color()) for ln in solid]
        assert len(set(colours)) == len(colours), f"{name}: two estimates share a colour in a panel"
        assert len(solid) <= plots.MAX_LINES_PER_PANEL
        for ln in solid:
            seen.append(ln.get_label())
            assert any(matplotlib.colors.to_hex(d.get_color()) == matplotlib.colors.to_hex(ln.get_color())
                       for d in dashed), f"{name}: no true value for {ln.get_label()}"
        legend_names = {t.get_text() for t in ax.get_legend().get_texts()}
        assert {ln.get_label() for ln in solid} <= legend_names
    assert sorted(seen) == sorted(expected_names), name
    assert "need not" in fig._suptitle.get_text()  # the figure says what must converge


def _run_checks(figs, robot_label):
    names = set()
    for key, (fig, res) in figs.items():
        _check_readable(key, fig)
        names.add(key.rsplit("/", 1)[-1])
        if key.endswith("estimates.png"):
            meta = res.metadata
            expected = list(meta["names_z"]) + list(meta["names_perp"])
            if "kinematic" not in key:
                expected += list(meta["names_d"])
            _check_estimates(key, fig, res, expected)
        if key.endswith("image_path.png"):
            texts = {t.get_text() for t in fig.axes[0].get_legend().get_texts()}
            assert {"start x(0)", "desired start x_d(0)", "actual x", "desired x_d"} <= texts
    assert names == {"errors.png", "depth.png", "torques.png", "commands.png", "image_path.png",
                     "estimates.png", "comparison.png"}, robot_label


@pytest.mark.slow
def test_paper_figures_are_readable(paper_figures):
    _run_checks(paper_figures, "paper")
    # the inverse-Jacobian torque peak (74.4 N m) is inside the axes, not cut
    fig, res = paper_figures["paper/inverse-jacobian/torques.png"]
    ax = fig.axes[0]
    assert not [ln for ln in ax.get_lines() if ln.get_gid() == plots.CLIP_GID]
    assert ax.get_ylim()[1] >= np.nanmax(res.tau)
    # the transpose law's first-millisecond spike (321.9 N m) is cut, marked and quoted
    fig, res = paper_figures["paper/transpose-jacobian/torques.png"]
    ax = fig.axes[0]
    assert ax.get_ylim()[1] < np.nanmax(np.abs(res.tau))
    assert [ln for ln in ax.get_lines() if ln.get_gid() == plots.CLIP_GID]
    peak = f"{np.nanmax(np.abs(res.tau)):.1f} N m"
    assert any(peak in t.get_text() for t in ax.get_legend().get_texts())


@pytest.mark.slow
def test_panda_figures_are_readable(panda_figures):
    _run_checks(panda_figures, "panda")
    fig, _ = panda_figures["panda/inverse-jacobian/estimates.png"]
    units = {ax.get_ylabel() for ax in _axes(fig)}
    assert {"â_z (depth) [m]", "â_z⊥ (image) [px m]", "â_d (dynamics) [kg m²]",
            "â_d (dynamics) [kg m]"} <= units


def test_the_outside_check_can_fail():
    fig, ax = plt.subplots()
    ax.plot([0, 1, 2], [0, 10, 1], label="y")
    ax.set(xlabel="t [s]", ylabel="y [m]", ylim=(-1, 2))
    ax.legend()
    fig.canvas.draw()
    assert _outside_unmarked(ax)
    with pytest.raises(AssertionError):
        _check_readable("synthetic", fig)
    plt.close(fig)


def test_cut_spike_is_marked_with_its_peak():
    t = np.linspace(0.0, 1.0, 1001)
    tau = np.column_stack([np.sin(6 * t), np.cos(6 * t)])
    tau[0, 1] = 300.0
    fig, ax = plt.subplots()
    plots._torque_axis(ax, t, tau, ["τ1", "τ2"])
    ax.set(xlabel="t [s]", ylabel="τ [N m]")
    ax.legend()
    fig.canvas.draw()
    assert ax.get_ylim()[1] < 300.0
    assert _outside_unmarked(ax) == []
    assert any("300.0 N m at t = 0.000 s" in x.get_text() for x in ax.get_legend().get_texts())
    plt.close(fig)


def test_parameter_units():
    assert plots.parameter_unit("a_z", "H[2,3]") == "m"
    assert plots.parameter_unit("a_zperp", "H[0,1]*panda_joint3.y") == "px m"
    assert plots.parameter_unit("a_d", "panda_link3.Izz") == "kg m²"
    assert plots.parameter_unit("a_d", "panda_link3.mx") == "kg m"
    assert plots.parameter_unit("a_d", "panda_link3.mx[g]") == "kg m"
    assert plots.parameter_unit("a_d", "link.m") == "kg"
    assert plots.parameter_unit("a_d", "a7") == "N m" and plots.parameter_unit("a_d", "a1") == "kg m²"


def _rows(rates):
    rows = []
    for c, ok in rates.items():
        for i, e in enumerate(np.linspace(0.0, 100.0, 20)):
            rows.append({"controller": c, "sample": i, "initial_error_px": float(e),
                         "converged": bool(ok(e)), "rms_error_last_5s_px": 0.2 if ok(e) else float("nan")})
    return rows


def test_sweep_figure_uses_the_console_bins_and_keeps_identical_curves_visible():
    rows = _rows({"inverse-jacobian": lambda e: True, "transpose-jacobian": lambda e: True,
                  "kinematic": lambda e: e < 50})
    fig = build_sweep_figure(rows, "synthetic:")
    a1, a2 = fig.axes
    fig.canvas.draw()
    curves = [ln for ln in a1.get_lines() if np.asarray(ln.get_xdata()).size == 4]
    assert len(curves) == 3
    centres = [np.round(np.asarray(ln.get_xdata(), dtype=float)) for ln in curves]
    assert all(np.allclose(c, [12, 38, 62, 88], atol=3) for c in centres)  # 25 px bins
    xs = [tuple(ln.get_xdata()) for ln in curves]
    assert len(set(xs)) == 3, "two laws drawn on top of each other"
    assert len({(ln.get_marker(), ln.get_linestyle()) for ln in curves}) == 3
    bins = [r["bin"] for r in success_table(rows) if r["controller"] == "kinematic"]
    assert bins == ["0-25 px", "25-50 px", "50-75 px", "75-100 px", "all"]
    for ax in (a1, a2):
        assert ax.get_legend() is not None and _outside_unmarked(ax) == []
    assert any("failed" in t.get_text() for t in a2.get_legend().get_texts())
    plt.close(fig)


def test_recorded_scene_has_a_colour_key(tmp_path):
    from visadapt import viz

    robot = load_robot("paper_3dof")
    sc = paper_scenario(duration=0.2)
    res = run(sc, "kinematic")
    page = viz.record_html(robot, sc.camera, res.t, res.q, res.x, res.x_d, tmp_path / "a.html",
                           camera_estimated=sc.camera).read_text(encoding="utf-8")
    assert "visadapt-legend" in page and "true camera" in page and "where the estimates put it" in page
    page = viz.record_html(robot, sc.camera, res.t, res.q, res.x, res.x_d,
                           tmp_path / "b.html").read_text(encoding="utf-8")
    assert "true camera" in page and "where the estimates put it" not in page
    assert "orange: camera where the estimates put it" in viz.legend_text(True)
