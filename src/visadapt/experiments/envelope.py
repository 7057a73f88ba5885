"""The sensing and actuation envelope: which real cameras and drives a law survives.

One cell is a 20 s run of the default scenario of ``visadapt run --robot NAME`` (generic
unknowns, wrong estimates, 40 px initial error, 1 kHz control) seen through a camera of a given
frame rate, latency and pixel noise, with the image velocity from filtered differences of the
delivered frames (what a real tracker gives). The grid is camera rate (15, 30, 60, 120 Hz) x
latency (0-3 frames) x noise (0, 0.5, 1, 2 px), plus rows for integer quantisation, 10 %
random dropouts, a 0.5 s burst of lost frames at 5 s, and torque limits at 50 % and 30 % of the
URDF's effort limits (these rows at 30 Hz, 1 frame, 0.5 px).

**Success** = no abort and RMS of the true image error over the last 5 s, per feature point
(``rms_per_point_px``: the stacked error's RMS over sqrt(N); one point: the same), at or below
``max(1 px, 3 x noise sigma)``: the run's convergence mark, :mod:`visadapt.runtime.convergence`.
The cells run in parallel (local processes or Dask, as :mod:`visadapt.experiments.sweep`); a
failed cell is a row with its status, never a lost map.

    visadapt envelope --robot panda --controller all --mode robust [--quick] [--workers N]

writes ``envelope.csv`` and ``envelope.png`` into ``out/envelope_<robot>_<mode>/``.
"""

from __future__ import annotations

import csv
import sys
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from ..errors import Interrupted
from ..model.robot import load_robot
from ..runtime.convergence import converged, convergence_limit_px, per_point_rms
from ..sim import SensorModel
from . import realism
from .batched import map_batches
from .parallel import map_parallel, raise_if_interrupted
from .scenarios.base import run
from .scenarios.generic import arm_scenario
from .scenarios.points import feature_points
from .scenarios.start_pose import start_for_torque_scale
from .sweep import error_status, finish_row

__all__ = ["Cell", "grid", "run_cell", "run_envelope", "success_threshold", "write_csv",
           "plot_envelope", "build_envelope_figure", "summarise"]

RATES_HZ = (15.0, 30.0, 60.0, 120.0)
LATENCIES = (0, 1, 2, 3)
NOISES_PX = (0.0, 0.5, 1.0, 2.0)
QUICK = ((15.0, 30.0, 60.0), (0, 2), (0.0, 1.0))
LAWS = ("inverse-jacobian", "transpose-jacobian", "kinematic")
#: robust measures ``--without`` can switch off: the loop's latency compensation
#: (:class:`~visadapt.runtime.options.LoopOptions`) and the law's null-space damping
#: (:class:`~visadapt.laws.robust.Robustness`)
LOOP_TOGGLES = ("predict_image",)
TOGGLES = (*LOOP_TOGGLES, "null_space_damping")
CSV_COLUMNS = ("robot", "features", "controller", "mode", "row", "camera_hz", "latency_frames", "noise_px",
               "quantize", "dropout", "burst_s", "torque_scale", "success", "threshold_px",
               "rms_error_last_5s_px", "rms_per_point_px", "max_error_px", "status",
               "aborted_at_s",
               "peak_command_over_limit", "refused_command_over_limit",
               "torque_saturation_events", "dropped_frames",
               "measurement_missing_steps", "without", "wall_time_s")


@dataclass(frozen=True)
class Cell:
    """One run of the envelope (plain data: it pickles to any worker)."""

    robot: str
    controller: str
    mode: str
    camera_hz: float
    latency_frames: int
    noise_px: float
    row: str = "grid"
    quantize: bool = False
    dropout: float = 0.0
    burst_s: float = 0.0
    torque_scale: float = 1.0
    duration: float = 20.0
    seed: int = 0
    without: tuple = ()
    features: str = ""  # --features of `visadapt run` ("3", "x,y,z;..."; "": the default)


def _nan_if_none(value) -> float:
    return float("nan") if value is None else float(value)


def success_threshold(noise_px: float) -> float:
    """The RMS per point [px] a cell must stay at or below: ``max(1 px, 3 x noise sigma)``
    (:func:`visadapt.runtime.convergence.convergence_limit_px`, the run status's mark)."""
    return convergence_limit_px(noise_px)


def grid(robot: str, controllers, mode: str, quick: bool = False, duration: float = 20.0,
         seed: int = 0, without=(), features: str = "") -> list[Cell]:
    """The envelope's cells: the rate x latency x noise grid (``quick``: 15/30/60 Hz x 0, 2
    frames x 0, 1 px) and the extra rows (quantisation, dropouts, burst, torque limits);
    ``duration`` [s] per cell, ``seed`` of the noise, dropouts and wrong estimates;
    ``without``: robust measures switched off (:data:`TOGGLES`, for before/after maps); ``features``:
    the feature points as ``visadapt run --features`` takes them ("": the arm's default)."""
    rates, lats, noises = QUICK if quick else (RATES_HZ, LATENCIES, NOISES_PX)
    cells = []
    for c in controllers:
        base = dict(robot=robot, controller=c, mode=mode, duration=duration, seed=seed,
                    without=tuple(without), features=str(features or ""))
        for hz in rates:
            for lat in lats:
                for sig in noises:
                    cells.append(Cell(camera_hz=hz, latency_frames=lat, noise_px=sig, **base))
        typical = dict(camera_hz=30.0, latency_frames=1, noise_px=0.5, **base)
        extra = [Cell(row="dropout 10 %", dropout=0.1, **typical),
                 Cell(row="burst 0.5 s", burst_s=0.5, **typical),
                 Cell(row="torque 30 %", torque_scale=0.3, **typical)]
        if not quick:
            extra += [Cell(row="quantised", quantize=True, **typical),
                      Cell(row="torque 50 %", torque_scale=0.5, **typical)]
        cells += extra
    return cells


def build(cell: Cell):
    """``(scenario, SensorModel)`` of a cell."""
    robot = load_robot(cell.robot, features=feature_points(cell.features) if cell.features else None)
    sc = arm_scenario(robot, duration=cell.duration, mode=cell.mode, seed=cell.seed)
    if cell.torque_scale != 1.0:  # drives too weak to hold the default start: start elsewhere

        q0 = start_for_torque_scale(robot, sc.q0, cell.torque_scale, cell.seed)
        if q0 is not sc.q0:
            sc = arm_scenario(robot, q0=q0, duration=cell.duration, mode=cell.mode, seed=cell.seed)
    if cell.without:
        off = {name: False for name in cell.without}
        sc = sc.with_(loop=replace(sc.loop, **{k: v for k, v in off.items() if k in LOOP_TOGGLES}),
                      robust=replace(sc.robust, **{k: v for k, v in off.items()
                                                   if k not in LOOP_TOGGLES}))
    if cell.torque_scale != 1.0:
        sc = realism.scale_torque_limits(sc, cell.torque_scale)
    sensors = SensorModel(noise_px=cell.noise_px, quantize=cell.quantize,
                          frame_period=1.0 / cell.camera_hz, latency_frames=cell.latency_frames,
                          velocity="difference", dropout=cell.dropout,
                          dropout_burst=(5.0, cell.burst_s) if cell.burst_s > 0 else None,
                          seed=cell.seed)
    return sc, sensors


def family(cell: Cell) -> tuple:
    """What cells of one batch share (:mod:`.batched`): arm, law, mode, duration and points
    (the camera, the drives and the robust measures may differ)."""
    return (cell.robot, cell.controller, cell.mode, cell.duration, cell.features)


def prepare(cell: Cell) -> tuple:
    """``(scenario, law, sensors)`` of ``cell`` (:func:`build`)."""
    sc, sensors = build(cell)
    return sc, cell.controller, sensors


def fill_row(row: dict, cell: Cell, sc, res) -> None:
    """Write the run ``res`` of ``cell`` (scenario ``sc``) into its ``row``. Success is
    judged on the RMS image error per feature point, ``rms_error_last_5s_px / sqrt(N)``
    (:func:`visadapt.runtime.convergence.converged`: the norm of the stacked 2N-vector grows
    as sqrt(N) for the same error at every point); one point: the two are equal."""
    s = res.summary()
    rms = s["rms_error_last_5s_px"]
    per_point = per_point_rms(rms, sc.robot.n_features)
    row.update(rms_error_last_5s_px=rms, rms_per_point_px=_nan_if_none(per_point),
               max_error_px=s["max_error_px"], status=res.status,
               peak_command_over_limit=s["peak_command_over_limit"],
               refused_command_over_limit=_nan_if_none(s["refused_command_over_limit"]),
               torque_saturation_events=s["torque_saturation_events"],
               dropped_frames=s["dropped_frames"],
               measurement_missing_steps=s["measurement_missing_steps"])
    if res.status != "ok":
        row["aborted_at_s"] = float(res.t[-1]) if res.t.size else 0.0
    row["success"] = bool(res.status == "ok" and converged(rms, sc.robot.n_features, cell.noise_px))


def run_cell(cell: Cell) -> dict:
    """Run one cell (:func:`fill_row`); never raises (a failure is a row with its status)."""
    row = blank_row(cell)
    t0 = time.perf_counter()
    try:
        sc, law, sensors = prepare(cell)
        res = run(sc, law, sensors=sensors)
        raise_if_interrupted(res)
        fill_row(row, cell, sc, res)
    except Interrupted:
        raise
    except Exception as exc:  # noqa: BLE001 -- a broken cell must not lose the map
        row["status"] = error_status(exc)
    return finish_row(row, t0)


def blank_row(cell: Cell) -> dict:
    """The CSV row of ``cell`` before it runs (NaN metrics, no success, no status)."""
    row = {k: v for k, v in asdict(cell).items() if k in CSV_COLUMNS}
    row["without"] = " ".join(cell.without)
    row.update(success=False, threshold_px=success_threshold(cell.noise_px),
               rms_error_last_5s_px=float("nan"), rms_per_point_px=float("nan"),
               max_error_px=float("nan"), status="",
               aborted_at_s=float("nan"), peak_command_over_limit=float("nan"),
               refused_command_over_limit=float("nan"),
               torque_saturation_events=0, dropped_frames=0, measurement_missing_steps=0)
    return row


def lost_cell(cell: Cell, exc: BaseException) -> dict:
    """The row of a cell whose task was lost (its worker process crashed)."""
    row = blank_row(cell)
    row["status"] = error_status(exc)
    return finish_row(row, time.perf_counter())


def run_envelope(cells, workers: int | None = None, dask_address: str | None = None,
                 progress: bool = True, batch: int = 1, engine: str = "exact", stop=None) -> list[dict]:
    """Run the cells on local processes (default: all cores) or on a Dask cluster; ``batch``
    > 1: up to that many cells of one family per task, simulated together
    (:mod:`.batched`; plant ``engine`` "exact": the same rows, "pool": equal to rounding).
    ``stop``: ends the map early with the rows done (:func:`~.parallel.map_parallel`)."""
    total, done = len(cells), [0]

    def report(row):
        done[0] += 1
        if progress:
            print(f"\renvelope {done[0]}/{total}  last: {row['controller']} "
                  f"{row['camera_hz']:g} Hz {row['latency_frames']} fr {row['noise_px']:g} px "
                  f"{row['row']} -> {'ok' if row['success'] else row['status'][:30]}   ", end="",
                  file=sys.stderr, flush=True)

    if batch > 1:
        rows = map_batches(__name__, cells, batch, workers, dask_address, report, engine, stop)
    else:
        rows = map_parallel(run_cell, cells, workers, dask_address, report, lost_cell, stop)
    if progress:
        print(file=sys.stderr)
    order = {c: i for i, c in enumerate(LAWS)}
    rows.sort(key=lambda r: (order.get(r["controller"], 9), r["row"] != "grid", r["row"],
                             r["camera_hz"], r["latency_frames"], r["noise_px"]))
    return rows


def write_csv(rows, path: str) -> str:
    """Write the rows with the columns :data:`CSV_COLUMNS`; returns ``path``."""
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in CSV_COLUMNS})
    return path


def summarise(rows) -> list[dict]:
    """Per law: grid success (all cells), typical-camera success (30 Hz, 1-2 frames,
    <= 1 px), each extra row's outcome, and the largest commanded torque / limit over all
    cells that reached the plant (aborted ones included: up to their abort; a command the
    torque stop refused is the ``refused`` entry: the largest over the cells)."""
    out = []
    for c in [law for law in LAWS if any(r["controller"] == law for r in rows)]:
        rs = [r for r in rows if r["controller"] == c]
        g = [r for r in rs if r["row"] == "grid"]
        typ = [r for r in g if r["camera_hz"] == 30 and r["latency_frames"] in (1, 2)
               and r["noise_px"] <= 1]
        peak = np.array([r["peak_command_over_limit"] for r in rs], dtype=float)
        refused = np.array([r.get("refused_command_over_limit", np.nan) for r in rs], dtype=float)
        out.append({
            "controller": c,
            "grid": (sum(r["success"] for r in g), len(g)),
            "typical": (sum(r["success"] for r in typ), len(typ)),
            "extra": {r["row"]: r for r in rs if r["row"] != "grid"},
            "peak_over_limit": float(np.nanmax(peak)) if np.isfinite(peak).any() else None,
            "refused_over_limit": (float(np.nanmax(refused)) if np.isfinite(refused).any()
                                   else None),
        })
    return out


def plot_envelope(rows, path: str, title: str = "") -> str:
    """Write :func:`build_envelope_figure` to ``path`` (envelope.png); returns ``path``."""
    import matplotlib.pyplot as plt

    fig = build_envelope_figure(rows, title)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return path


def build_envelope_figure(rows, title: str = ""):
    """The envelope figure, open: per law a heatmap of RMS over the last 5 s per point [px]
    (log colour), camera rate across, (latency, noise) down; failed cells marked with x
    (aborted) or o (RMS above the threshold); the extra rows below the grid. The layout is
    constrained (titles, colour bar and key never overlap) and the title wrapped to the
    figure's width, for one law or three."""
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    from matplotlib.lines import Line2D

    laws = [c for c in LAWS if any(r["controller"] == c for r in rows)]
    grid_rows = [r for r in rows if r["row"] == "grid"]
    rates = sorted({r["camera_hz"] for r in grid_rows})
    ys = sorted({(r["latency_frames"], r["noise_px"]) for r in grid_rows})
    extras = sorted({r["row"] for r in rows if r["row"] != "grid"})
    labels = [f"{lat} fr, {sig:g} px" for lat, sig in ys] + [f"{e} (30 Hz, 1 fr, 0.5 px)"
                                                           for e in extras]
    width = 2.6 * len(laws) + 3.6
    fig, axes = plt.subplots(1, len(laws), figsize=(width, 0.32 * len(labels) + 2.6),
                             squeeze=False, layout="constrained")
    norm = LogNorm(vmin=0.05, vmax=100.0)
    im = None
    for ax, c in zip(axes[0], laws, strict=True):
        rs = [r for r in rows if r["controller"] == c]
        M = np.full((len(labels), len(rates)), np.nan)
        marks = []
        for r in rs:
            if r["row"] == "grid":
                i, j = ys.index((r["latency_frames"], r["noise_px"])), rates.index(r["camera_hz"])
            else:
                i, j = len(ys) + extras.index(r["row"]), rates.index(30.0) if 30.0 in rates else 0
            rms = float(r.get("rms_per_point_px", r["rms_error_last_5s_px"]))
            M[i, j] = np.clip(rms, 0.05, 100.0) if np.isfinite(rms) else 100.0
            if not r["success"]:
                marks.append((j, i, "x" if r["status"] != "ok" else "o"))
        im = ax.imshow(M, norm=norm, cmap="viridis_r", aspect="auto")
        for j, i, m in marks:
            ax.plot(j, i, marker=m, color="red", ms=8, mew=2, mfc="none")
        ok = sum(r["success"] for r in rs)
        ax.set_title(f"{c}\n{ok}/{len(rs)} succeed", fontsize=9)
        ax.set_xticks(range(len(rates)), [f"{r:g} Hz" for r in rates], fontsize=8)
        ax.set_yticks(range(len(labels)), labels if ax is axes[0][0] else [], fontsize=7)
        if extras:
            ax.axhline(len(ys) - 0.5, color="w", lw=2)
    fig.colorbar(im, ax=list(axes[0]), label="RMS last 5 s per point [px]", shrink=0.9)
    key = [Line2D([], [], ls="none", marker="x", color="red", mew=2, ms=7, label="aborted"),
           Line2D([], [], ls="none", marker="o", color="red", mew=2, ms=7, mfc="none",
                  label="RMS above max(1 px, 3 sigma)")]
    fig.legend(handles=key, loc="outside lower center", ncol=2, fontsize=8, frameon=False)
    if title:
        fig.suptitle(textwrap.fill(title, width=max(30, int(width * 12))), fontsize=9)
    return fig
