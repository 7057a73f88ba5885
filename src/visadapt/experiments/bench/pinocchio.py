"""The Pinocchio baseline of ``visadapt bench``: exactly the Pinocchio calls one controller
step makes, as bare calls on the same model and state, and a counter that proves it (the
bench refuses to report a ratio when one step's calls and the baseline's differ;
``tests/test_bench.py`` checks them for every law and arm)."""

from __future__ import annotations

import contextlib
from collections import Counter

import numpy as np

from ...regressors.slotine_li import polarised_velocities


@contextlib.contextmanager
def count_pinocchio_calls():
    """Count the calls of every function of the ``pinocchio`` module made inside the block
    (through ``pinocchio.<name>``, as visadapt calls them); yields a :class:`Counter` by
    function name. The module is restored on exit."""
    import pinocchio as pin

    counts: Counter = Counter()
    saved = {}
    for name, fn in list(vars(pin).items()):
        if name.startswith("_") or isinstance(fn, type) or not callable(fn):
            continue
        saved[name] = fn

        def counted(*args, _name=name, _fn=fn, **kwargs):
            counts[_name] += 1
            return _fn(*args, **kwargs)

        setattr(pin, name, counted)
    try:
        yield counts
    finally:
        for name, fn in saved.items():
            setattr(pin, name, fn)


def pinocchio_baseline(ctrl, t: float, inputs: dict):
    """The Pinocchio calls one ``ctrl.step(t, **inputs)`` (t [s]) makes, as bare calls on the
    same model and state: returns a function making them.

    * the feature kinematics: ``computeJointJacobians``, and on serial chains
      (:meth:`KinematicRegressor.fused_available`) ``computeJointKinematicRegressor``;
    * the posture option: ``difference`` (to q_rest);
    * the torque laws: the Slotine-Li regressor's ``computeJointTorqueRegressor`` calls at the
      step's own velocities (two; three with split gravity).

    ``tests/test_bench.py`` counts the calls of a step and of this baseline.
    """
    import pinocchio as pin


    image = ctrl.image
    model = image.robot.model
    data = model.createData()
    q, dq = inputs["q"], inputs["dq"]
    calls = [("computeJointJacobians", (model, data, q))]
    if image.kin.fused_available():
        calls.append(("computeJointKinematicRegressor",
                      (model, data, image.robot.ee_joint, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)))
    if ctrl.posture_gain:
        calls.append(("difference", (model, q, ctrl.q_rest)))
    if ctrl.uses_dynamics:
        res = ctrl.step(t, **inputs)
        split = ctrl.dynamics.split_gravity
        v1, v2 = polarised_velocities(dq, res.dq_r, split, np.empty((2, model.nv)))
        zero = np.zeros(model.nv)
        reg = "computeJointTorqueRegressor"
        calls.append((reg, (model, data, q, v1, res.ddq_r)))
        if split:
            calls += [(reg, (model, data, q, v2, zero)), (reg, (model, data, q, zero, zero))]
        else:
            calls.append((reg, (model, data, q, v2, res.ddq_r)))

    def run():  # looked up at each call, as the controller does (pinocchio.<name>)
        for name, args in calls:
            getattr(pin, name)(*args)

    return run
