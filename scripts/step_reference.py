"""Save, or check, the controller steps of seeded random states (``tests/data/step_reference.npz``).

    python scripts/step_reference.py [--check] [--out tests/data/step_reference.npz]

Every law (inverse-Jacobian, transpose-Jacobian, kinematic) in paper and robust mode, on the
paper's arm, the Panda with 1 and 3 feature points, both backends: started controllers
stepped on seeded random configurations, velocities, image points and estimates, some at a
held set-point (dx_d = ddx_d = 0), some with a joint in its limit band, some with the image
observer's noise estimate set. ``tests/test_step_reference.py`` asserts that the step gives
exactly these numbers: a change that makes the step cheaper must not change what it returns.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

FIELDS = ("command", "rates", "error", "z_hat", "sigma_min", "s", "dq_r", "ddq_r", "damped", "J_hat")
LAWS = ("inverse-jacobian", "transpose-jacobian", "kinematic")
DEFAULT = Path(__file__).resolve().parent.parent / "tests" / "data" / "step_reference.npz"
STATES = 4  # seeded states per controller


def scenarios():
    """``name -> scenario`` of the cases, each built when called (a robot load apiece)."""
    from functools import cache

    from visadapt.experiments.scenarios.generic import arm_scenario
    from visadapt.experiments.scenarios.paper import paper_scenario
    from visadapt.model.robot import load_robot
    from visadapt.runtime.trajectories import Constant

    @cache
    def panda(points: int):
        robot = load_robot("panda")
        return robot if points == 1 else robot.with_features([[0.0, 0.0, 0.0], [0.05, 0.0, 0.02],
                                                               [0.0, 0.04, 0.06]])

    return {
        "paper-paper": lambda: paper_scenario(mode="paper"),
        "paper-robust": lambda: paper_scenario(mode="robust"),
        "panda1-robust": lambda: arm_scenario(panda(1)),
        "panda1-paper": lambda: arm_scenario(panda(1), mode="paper"),
        # a fixed target (the cases draw their own desired points): the default rigid-motion
        # image of three points takes seconds to build
        "panda3-robust": lambda: arm_scenario(panda(3), trajectory=Constant(np.full(6, 300.0))),
    }


def started(sc, ctrl):
    """``(measure, state)``: the scenario's feature measurement and ``ctrl`` begun at q0."""
    from visadapt.camera.features import FeatureMeasurement

    measure = FeatureMeasurement(sc.robot, sc.camera)
    x0 = measure(sc.q0, np.zeros(sc.robot.nv))[0]
    # the start certificate only refuses a start, it changes nothing in the begun state: not
    # this check's subject, and seconds of sampling for the 3-point Panda
    parameter_set, ctrl.parameter_set = ctrl.parameter_set, None
    try:
        return measure, ctrl.begin(0.1, q=sc.q0, x=x0, x_d=sc.trajectory(0.1)[0])
    finally:
        ctrl.parameter_set = parameter_set


def cases(sc, start, seed: int):
    """``(state, measurement, reference)`` of the seeded states (module docstring), from
    ``start`` (:func:`started`; the begun state does not depend on the backend)."""
    from visadapt.laws.state import Measurement, Reference

    measure, base = start
    r = sc.robot
    rng = np.random.default_rng(seed)
    lower, upper = r.model.lowerPositionLimit, r.model.upperPositionLimit
    for i in range(STATES):
        angles = r.angles(sc.q0) + 0.1 * rng.standard_normal(r.nv)
        if i == 2 and np.all(np.isfinite(lower)) and np.all(upper - lower < 100):
            angles[0] = upper[0] - 0.02  # a joint in its limit band (robust mode's term)
        q = r.configuration(angles)
        dq = 0.3 * rng.standard_normal(r.nv)
        x, dx, _ = measure(q, dq)
        t = 0.3 + 2.0 * rng.random()
        x_d = x + 20.0 * rng.standard_normal(x.size)
        dx_d, ddx_d = 30.0 * rng.standard_normal(x.size), 50.0 * rng.standard_normal(x.size)
        if i == 1:  # a held set-point
            dx_d, ddx_d = np.zeros_like(dx_d), np.zeros_like(ddx_d)
        state = base.with_estimates(base.estimates * (1.0 + 0.1 * rng.standard_normal(base.estimates.size)))
        if i == 3:
            state = state.with_image_noise(0.4)
        yield state, Measurement(t, q, dq, x + rng.standard_normal(x.size), dx + rng.standard_normal(x.size)), \
            Reference(x_d, dx_d, ddx_d)


def record(res) -> np.ndarray:
    """One StepResult as one float vector: each field's size (-1: None) in :data:`FIELDS`
    order, then the fields' values (raveled, in that order; booleans as 0 / 1)."""
    values = [getattr(res, f) for f in FIELDS]
    sizes = [-1.0 if v is None else float(np.size(v)) for v in values]
    return np.concatenate([sizes] + [np.ravel(np.asarray(v, dtype=float)) for v in values if v is not None])


def differing(got: np.ndarray, want: np.ndarray) -> list[str]:
    """The fields in which two :func:`record` vectors differ (bit for bit)."""
    if got.shape == want.shape and np.array_equal(got, want):
        return []
    m = len(FIELDS)
    if not np.array_equal(got[:m], want[:m]):
        return ["(which fields are set, or their sizes)"]
    bad, offset = [], m
    for f, size in zip(FIELDS, want[:m].astype(int), strict=True):
        size = max(size, 0)
        if not np.array_equal(got[offset:offset + size], want[offset:offset + size]):
            bad.append(f)
        offset += size
    return bad


def results():
    """``"scenario/law/backend/i" -> record`` of every case (:func:`record`)."""
    out = {}
    for name, make in scenarios().items():
        sc = make()
        for law in LAWS:
            start = None
            for backend in ("numpy", "numba"):
                ctrl = sc.controller(law, backend=backend)
                start = start or started(sc, ctrl)
                for i, (state, m, ref) in enumerate(cases(sc, start, seed=_seed(name, law))):
                    out[f"{name}/{law}/{backend}/{i}"] = record(ctrl.step(state, m, ref))
    return out


def _seed(name: str, law: str) -> int:
    """The seed of a scenario's and law's states (both backends step the same states)."""
    return sum(map(ord, name + law))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DEFAULT)
    ap.add_argument("--check", action="store_true", help="compare with the saved file instead")
    args = ap.parse_args()
    got = results()
    if args.check:
        saved = dict(np.load(args.out))
        bad = sorted(k for k in saved.keys() | got.keys()
                     if k not in saved or k not in got or differing(got[k], saved[k]))
        print(f"{len(saved)} saved steps, {len(bad)} differ" + "".join(f"\n  {k}" for k in bad[:20]))
        return 1 if bad else 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **got)
    tmp.replace(args.out)
    print(f"saved {len(got)} steps to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
