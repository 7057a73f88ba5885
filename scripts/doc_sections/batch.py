"""Tables of ``python scripts/batch_timing.py`` (docs/performance.md, "Many starts at once"):
what lock-step batching buys on one process, and where one single run's time goes."""

from __future__ import annotations

from .common import header, script, table

#: (row label, robot, law, starts, duration [s], repeats) of the sweep rows, one process
SWEEPS = (("paper arm, 100 starts x 10 s", "paper_3dof", "inverse-jacobian", 100, 10.0, 1),
          ("paper arm, 40 starts x 5 s (median of 2)", "paper_3dof", "inverse-jacobian", 40, 5.0, 2))
#: (row label, robot, law, starts, duration [s]) of the map row: one at a time against `pool`
MAP = ("Panda, 10 starts x 20 s", "panda", "inverse-jacobian", 10, 20.0)
#: the phase split's runs: (row label, robot, law, duration [s])
PHASES = (("paper arm", "paper_3dof", "inverse-jacobian", 5.0), ("Panda", "panda", "inverse-jacobian", 5.0))


def _cpu(cpu: float, base: float) -> str:
    return f"{cpu:.1f} s ({base / cpu:.2f}x)"


def _map_minutes(seconds: float) -> str:
    return f"{seconds / 60:.0f} min"


@header("starts, inverse-Jacobian", "one at a time, CPU", "batched, `exact`", "batched, `pool`",
        "rows equal", "1000 x 20 s map on 2 processes (extrapolated)")
def batch_timing() -> str:
    """`python scripts/batch_timing.py --skip phases agreement` with the sweeps of ``SWEEPS`` and
    the map of ``MAP``: CPU time of one process, the variants timed in turns."""
    bt = script("scripts/batch_timing.py")
    rows = []
    for label, robot, law, samples, duration, repeats in SWEEPS:
        s = bt.sweep(robot, law, samples, duration, repeats)
        base = s["medians"]["single"][1]
        rows.append([label, f"{base:.1f} s", _cpu(s["medians"]["exact"][1], base),
                     _cpu(s["medians"]["pool"][1], base), "yes" if s["rows_equal"] else "no", "-"])
    label, robot, law, starts, duration = MAP
    m = bt.map_estimate(robot, law, starts, duration)
    base = m["single"]["cpu_s"]
    rows.append([label, f"{base:.1f} s", "-", _cpu(m["pool"]["cpu_s"], base), "-",
                 f"{_map_minutes(m['single']['map_1000x20s_on_2_processes_s'])} one at a time, "
                 f"{_map_minutes(m['pool']['map_1000x20s_on_2_processes_s'])} `pool`"])
    return table(batch_timing.header, rows)


@header("run (5 s, inverse-Jacobian)", "CPU per control instant", "phases (share of the instant)",
        "one ABA call: `aba` / `abaInParallel` per start")
def batch_phases() -> str:
    """`python scripts/batch_timing.py --skip agreement sweep map --map-duration 5`: one single
    run's CPU time per control instant by phase, and the bare ABA calls."""
    bt = script("scripts/batch_timing.py")
    rows = []
    for label, robot, law, duration in PHASES:
        split, p = bt.phase_split(robot, law, duration), bt.phases(robot, law, duration)
        total = split["total_us"]
        parts = ", ".join(f"{k} {max(0.0, 100 * v / total):.0f} %"  # (a phase under the timer's cost: 0)
                          for k, v in sorted(split["phases"].items(), key=lambda kv: -kv[1]))
        rows.append([label, f"{total:.1f} µs", parts, f"{p['aba_us']:.2f} / {p['aba_pool_us']:.2f} µs"])
    return table(batch_phases.header, rows)
