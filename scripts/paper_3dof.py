"""The paper's simulation with the library API (what `visadapt paper` does, in 30 lines).

    python scripts/paper_3dof.py [--duration 30] [--out out/paper_script]
"""

import argparse
import os

from visadapt.experiments.scenarios.base import run, true_values
from visadapt.experiments.scenarios.paper import paper_scenario
from visadapt.viz.plots import comparison_figure, controller_figures

parser = argparse.ArgumentParser()
parser.add_argument("--duration", type=float, default=30.0)
parser.add_argument("--out", default=os.path.join("out", "paper_script"))
args = parser.parse_args()

scenario = paper_scenario(duration=args.duration)  # paper gains, estimates, q(0), 5 ms ZOH
print("a_z =", scenario.image.names_z, "true", scenario.a_z, "initial", scenario.a_z_hat0)
print("a_z_perp =", scenario.image.names_perp, "true", scenario.a_zperp, "initial", scenario.a_zperp_hat0)

results = {}
for law in ("inverse-jacobian", "transpose-jacobian", "kinematic"):
    result = run(scenario, law)
    result.save(os.path.join(args.out, law))
    controller_figures(result, os.path.join(args.out, law), true_values(scenario), title=f"{law}:")
    s = result.summary()
    print(f"{law:>20}: {s['status']}, RMS last 5 s {s['rms_error_last_5s_px']:.3f} px, "
          f"depth estimate {s['estimated_depth_range_m']} m")
    results[law] = result
comparison_figure(results, os.path.join(args.out, "comparison.png"))
