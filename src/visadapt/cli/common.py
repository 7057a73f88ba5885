"""Shared pieces of the command line (:mod:`visadapt.cli.main`): the help formatter, argument
parsing helpers, the camera-realism flags, and running and reporting the laws of a scenario."""

from __future__ import annotations

import argparse
import sys

from ..errors import InputError
from .args import POSITIVE, SEED, nothing, number
from .interrupts import SignalGuard

CONTROLLER_CHOICES = ("inverse-jacobian", "transpose-jacobian", "kinematic", "all")
#: the largest --latency-frames (a camera that late never delivers a frame in a run)
MAX_LATENCY_FRAMES = 10_000


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Appends '(default: ...)' to every option help that has a meaningful default and does
    not already name it (None, False and suppressed defaults are not shown)."""

    def _get_help_string(self, action):
        text = action.help or ""
        d = action.default
        if (d is None or d is False or d is argparse.SUPPRESS or "%(default)" in text
                or "default" in text.lower() or not action.option_strings):
            return text
        return text + " (default: %(default)s)"


def controller_names(choice: str) -> list[str]:
    """The laws a ``--controller`` choice names (``all``: the three)."""
    return list(CONTROLLER_CHOICES[:3]) if choice == "all" else [choice]


def parse_floats(text: str, name: str, n: int | None = None) -> list[float]:
    """Comma-separated numbers of the flag ``name`` (exactly ``n`` of them when given)."""
    try:
        vals = [float(v) for v in text.replace(" ", "").split(",") if v]
    except ValueError as exc:
        raise InputError(f"{name}: expected comma-separated numbers, got '{text}'") from exc
    if n is not None and len(vals) != n:
        raise InputError(f"{name}: expected {n} comma-separated numbers, got {len(vals)}")
    return vals


def summary_table(rows: list[dict]) -> str:
    """Fixed-width table of summary.json rows (columns as wide as their widest entry).

    ``|Δx(0)| task`` is the initial error against the task's desired trajectory
    (``task_initial_error_px``): in robust mode the reference the law tracks starts at the
    current image point, so its own initial error (``initial_error_px``) is about 0.
    """
    head = ("controller", "|Δx(0)| task px", "final px", "RMS last 5 s px", "max px",
            "max|τ| N m", "min σ(Ĵ*)", "wall s", "status")

    def f(v, fmt):
        return "-" if v is None or (isinstance(v, float) and v != v) else format(v, fmt)

    table = []
    for s in rows:
        tau = s.get("max_abs_torque")
        tau_s = "-" if not tau or any(v is None for v in tau) else f"{max(tau):.1f}"
        e0 = s.get("task_initial_error_px")
        e0 = s["initial_error_px"] if e0 is None else e0
        table.append((s["controller"], f(e0, ".2f"), f(s["final_error_px"], ".3f"),
                      f(s["rms_error_last_5s_px"], ".3f"), f(s["max_error_px"], ".2f"), tau_s,
                      f(s["min_sigma_Jstar_hat"], ".1f"), f(s["wall_time_s"], ".2f"), s["status"]))
    widths = [max([len(h)] + [len(str(r[i])) for r in table]) for i, h in enumerate(head)]

    def line(vals):
        cells = [f"{v:<{w}}" if i in (0, len(vals) - 1) else f"{v:>{w}}"
                 for i, (v, w) in enumerate(zip(vals, widths, strict=True))]
        return "  ".join(cells).rstrip()

    return "\n".join([line(head)] + [line(r) for r in table])


def sensor_settings(args, file_sensing: dict | None = None):
    """SensorModel from the camera and lost-frame flags (:mod:`visadapt.experiments.realism`); a scenario
    file's ``[sensing]`` values fill in the flags left at their defaults."""
    from ..experiments import realism

    f = dict(file_sensing or {})

    def pick(flag, key, default):
        value = getattr(args, flag, default)
        return f.get(key, default) if value == default or value is None else value

    return realism.sensor_model(
        noise_px=pick("noise_px", "noise_px", 0.0), quantize=pick("quantize", "quantize", False),
        camera_hz=pick("camera_hz", "camera_hz", None),
        latency_frames=pick("latency_frames", "latency_frames", 0),
        velocity=pick("velocity", "velocity", "model"),
        velocity_filter=pick("velocity_filter", "velocity_filter", None),
        dropout=pick("dropout", "dropout", 0.0), dropout_burst=pick("dropout_burst",
                                                                    "dropout_burst", None),
        seed=pick("sensor_seed", "seed", 0))


def add_sensor_flags(p) -> None:
    """The camera-realism and actuation flags of ``visadapt paper`` and ``visadapt run``."""
    g = p.add_argument_group("camera realism (sampled timing only)")
    g.add_argument("--noise-px", type=float, default=0.0, help="pixel noise sigma [px]")
    g.add_argument("--quantize", action="store_true", help="round pixels to integers")
    g.add_argument("--camera-hz", type=POSITIVE, default=None,
                   help="camera frame rate [Hz], any value (frames timestamped and held; "
                        "default: a frame at every control step)")
    g.add_argument("--latency-frames", type=number(int, lo=0, hi=MAX_LATENCY_FRAMES), default=0,
                   help="camera latency [frames]")
    g.add_argument("--velocity", choices=("model", "difference"), default="model",
                   help="image velocity: true model, or filtered difference of measurements")
    g.add_argument("--sensor-seed", type=SEED, default=0, help="seed of the pixel noise")
    add_realism_flags(p)


def actuation(sc, args, file_run: dict | None = None):
    """``sc`` with ``--control-hz`` (or the file's ``[run] control_hz``) and
    ``--torque-scale`` (``[run] torque_scale``) applied (:mod:`visadapt.experiments.realism`)."""
    from ..experiments import realism

    f = file_run or {}
    hz = args.control_hz if getattr(args, "control_hz", None) is not None else f.get("control_hz")
    period = realism.control_period(hz)
    if period is not None:
        sc = sc.with_(control_period=period,
                      integrator_step=realism.integrator_step_for(period, sc.integrator_step))
    scale = (args.torque_scale if getattr(args, "torque_scale", None) is not None
             else f.get("torque_scale"))
    return realism.scale_torque_limits(sc, scale)


def run_and_report(scenario, controllers, out, timing, plots, progress, title_prefix="",
                    sensors=None, strict=None, guard=None, save_kw=None, run_kw=None):
    """Run each law, save it into ``out`` (an entered :class:`visadapt.cli.outputs.OutputFolder`)
    and print the summary table; each law's status is noted on ``out`` (its exit code,
    :mod:`visadapt.cli.outcome`). Under ``guard`` a SIGINT/SIGTERM stops the law in progress,
    saves its partial result (status "interrupted: ...") and raises Interrupted. ``run_kw``:
    more keyword arguments of :func:`visadapt.experiments.scenarios.base.run` (e.g. ``servo_lag``)."""
    from ..experiments.scenarios.base import run, true_values

    if plots:  # (matplotlib's figures: loaded only when drawn)
        from ..viz.plots import comparison_figure, controller_figures
    guard = guard or SignalGuard()
    results, rows = {}, []
    ctrl_kw = {} if strict is None else {"strict": True, "rank_threshold": strict}
    for kind in controllers:
        with guard.during("simulating"):
            res = run(scenario, kind, timing=timing, progress=progress, sensors=sensors,
                      controller_options=ctrl_kw, wrap=guard.wrap, **(run_kw or {}))
        interrupted = guard.mark(res)
        folder = out.sub(kind)
        with guard.during("saving") if not interrupted else nothing():
            res.save(folder, **(save_kw or {}))
            summary = res.summary()
            out.note_status(kind, summary["status"])
            rows.append(summary)
            results[kind] = res
            if plots and not interrupted:
                controller_figures(res, folder, true_values(scenario), title=f"{title_prefix}{kind}:")
        if interrupted:
            print(summary_table(rows))
            print(f"partial result of {kind} saved in {out.partial_path(kind)}", file=sys.stderr)
            guard.check()
    with guard.during("saving"):
        if plots and len(results) > 1:
            comparison_figure(results, out.sub("comparison.png"))
    print(summary_table(rows))
    print(f"results in {out.path}/<controller>/(summary.json, result.npz"
          + (", *.png)" if plots else ")"))
    return results


def add_realism_flags(p) -> None:
    """The actuation flags ``--control-hz``, ``--torque-scale`` and the lost-frame flags
    ``--dropout``, ``--dropout-burst``, ``--velocity-filter`` (the camera flags
    ``--camera-hz``, ``--latency-frames``, ``--noise-px``, ... are the CLI's sensor group)."""
    g = p.add_argument_group("sensing and actuation of a real set-up")
    g.add_argument("--control-hz", type=float, default=None,
                   help="control rate [Hz] (default: the scenario's, 1 kHz for any arm)")
    g.add_argument("--dropout", type=float, default=0.0,
                   help="fraction of camera frames lost at random, in [0, 1)")
    g.add_argument("--dropout-burst", default=None, metavar="START,DURATION",
                   help="lose every frame in [START, START + DURATION) s (marker occluded)")
    g.add_argument("--velocity-filter", type=float, default=None,
                   help="time constant of the difference-velocity low-pass [s] (default 0.01)")
    g.add_argument("--torque-scale", type=float, default=None,
                   help="scale the effort limits (e.g. 0.3 for 30 %% of the URDF's)")
