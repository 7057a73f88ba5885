"""``visadapt bench``'s results as fixed-width text tables (:func:`format_tables`)."""

from __future__ import annotations

from .realtime import format_realtime
from .servo import format_servo

__all__ = ["format_tables"]


def format_tables(result: dict) -> str:
    """The bench as fixed-width text tables."""
    lines = []
    m = result.get("machine", {})
    lines.append(f"machine: {m.get('cpu', '?')} ({m.get('cores', '?')} cores), backend "
                 f"{m.get('backend', '?')}, numpy {m.get('numpy', '?')}, pinocchio "
                 f"{m.get('pinocchio', '?')}")

    def step_table(title, rows, extra=()):
        lines.append("")
        lines.append(title)
        head = ["robot", "controller", "dof", "N", "median µs", "min µs", "max µs",
                "pinocchio µs", "ratio", *[e[0] for e in extra]]
        w = [11, 19, 4, 3, 10, 8, 9, 12, 6] + [e[2] for e in extra]
        lines.append("  ".join(f"{h:>{wi}}" for h, wi in zip(head, w, strict=True)))
        for r in rows:
            vals = [r["robot"], r["controller"], r["dof"], r["features"],
                    f"{r['median_us']:.1f}", f"{r['min_us']:.1f}", f"{r['max_us']:.1f}",
                    f"{r['pinocchio_us']:.1f}", f"{r['ratio']:.2f}"]
            for _, key, _w in extra:
                v = r.get(key)
                vals.append("-" if v is None else (f"{v:.1f}" if isinstance(v, float) else
                                                   str(v)))
            lines.append("  ".join(f"{v!s:>{wi}}" for v, wi in zip(vals, w, strict=True)))

    step_table("controller step (public Controller.step)", result["steps"],
               extra=(("numpy µs", "numpy_median_us", 9),))
    by_calls: dict = {}
    for r in result["steps"]:
        key = ", ".join(f"{n} x{c}" for n, c in sorted(r.get("pinocchio_calls", {}).items()))
        by_calls.setdefault(key, []).append(f"{r['robot']}/{r['controller']}")
    for key, cases in by_calls.items():
        lines.append(f"  pinocchio baseline = {key or '(none)'}: {len(cases)} rows "
                     f"({', '.join(cases[:3])}{', ...' if len(cases) > 3 else ''})")
    lines.append("")
    lines.append("simulations")
    lines.append(f"{'case':>18}  {'controller':>19}  {'simulated s':>11}  {'wall s':>7}  "
                 f"{'x real time':>11}  status")
    for r in result["simulations"]:
        lines.append(f"{r['case']:>18}  {r['controller']:>19}  {r['simulated_s']:>11.1f}  "
                     f"{r['wall_s']:>7.2f}  {r['realtime_factor']:>11.1f}  {r['status']}"
                     + (f" (CPU {r['cpu_s']:.2f} s)" if "cpu_s" in r else ""))

    lines.extend(format_servo(result.get("servo", [])))
    if "realtime" in result:
        lines.extend(format_realtime(result["realtime"]))
    step_table("scaling with the DOF (synthetic chains, 1 point)", result["scaling_dof"])
    step_table("scaling with the feature points", result["scaling_features"],
               extra=(("rank ok", "full_row_rank", 7),))
    return "\n".join(lines)
