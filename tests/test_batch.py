"""Lock-step batches (visadapt.sim.batch): every start equals its single run (bit for bit with
the exact engine, to rounding with the pool engine), a start that leaves its bounds stops alone,
a start that raises returns its error, and bad batches are one-line typed errors."""

from __future__ import annotations

import numpy as np
import pytest

from visadapt.errors import InputError
from visadapt.experiments.batched import batch_start
from visadapt.experiments.scenarios.base import run
from visadapt.experiments.sweep import build_scenario, make_specs
from visadapt.sim import Bounds, simulate
from visadapt.sim.batch import BatchStart, simulate_batch
from visadapt.sim.batch_plant import TorqueBatch

LAWS = ("inverse-jacobian", "transpose-jacobian", "kinematic")
DURATION = 0.5


@pytest.fixture(scope="module")
def scenarios():
    """Three robust-mode starts of the paper arm (0, 40 and 80 px initial error), 0.5 s."""
    specs = make_specs("paper_3dof", ["kinematic"], "robust", 3, 80.0, seed=2, duration=DURATION)
    return [build_scenario(s) for s in specs]


def _fields(res) -> tuple:
    return res.t, res.q, res.dq, res.x, res.x_d, res.estimates


def _stopping(start: BatchStart) -> BatchStart:
    """``start`` with a joint-speed bound it leaves early (it aborts, the others go on)."""
    return BatchStart(**{**start.__dict__, "bounds": Bounds(max_joint_speed=0.02)})


@pytest.mark.parametrize("law", LAWS)
def test_each_start_equals_its_single_run_and_a_stopped_one_stops_alone(scenarios, law):
    starts = [batch_start(sc, law) for sc in scenarios]
    starts.append(_stopping(batch_start(scenarios[2], law)))
    singles = [run(sc, law) for sc in scenarios]
    s = starts[-1]
    singles.append(simulate(s.robot, s.camera, scenarios[2].controller(law), s.trajectory, s.q0,
                            s.dq0, s.duration, s.control_period, s.integrator_step,
                            torque_limits=s.torque_limits, bounds=s.bounds, loop=s.loop))
    batch = simulate_batch(starts)
    assert [r.status for r in batch] == [r.status for r in singles]
    assert [r.status for r in batch[:3]] == ["ok"] * 3
    assert batch[3].status.startswith("aborted: joint speed")  # stopped alone, early
    assert batch[3].t.size < batch[0].t.size
    for one, many in zip(singles, batch, strict=True):
        for a, b in zip(_fields(one), _fields(many), strict=True):
            assert np.array_equal(a, b, equal_nan=True)  # bit-identical
        assert one.summary()["final_error_px"] == many.summary()["final_error_px"]


def test_the_pool_engine_agrees_to_rounding(scenarios):
    law = "transpose-jacobian"
    starts = [batch_start(sc, law) for sc in scenarios]
    singles = [run(sc, law) for sc in scenarios]
    for one, many in zip(singles, simulate_batch(starts, engine="pool"), strict=True):
        assert many.status == one.status == "ok"
        assert np.max(np.abs(many.x - one.x)) < 1e-9  # px
        assert np.max(np.abs(many.q - one.q)) < 1e-12  # rad


def test_a_start_that_raises_returns_its_error_and_the_others_go_on(scenarios):
    law = "kinematic"
    good = batch_start(scenarios[0], law)
    target = scenarios[1].trajectory

    def broken(t):
        if t > 0.1:
            raise RuntimeError("target lost")
        return target(t)

    bad = BatchStart(**{**batch_start(scenarios[1], law).__dict__, "trajectory": broken})
    res = simulate_batch([bad, good])
    assert isinstance(res[0], RuntimeError) and "target lost" in str(res[0])
    assert res[1].status == "ok" and res[1].t[-1] == pytest.approx(DURATION)


def test_bad_batches_are_one_line_typed_errors(scenarios):
    law = "kinematic"
    start = batch_start(scenarios[0], law)
    with pytest.raises(InputError, match="at least one start"):
        simulate_batch([])
    with pytest.raises(InputError, match="sequence of BatchStart"):
        simulate_batch(start)
    with pytest.raises(InputError, match="start 1 must be a BatchStart"):
        simulate_batch([start, {"q0": 0}])
    shorter = BatchStart(**{**batch_start(scenarios[1], law).__dict__, "duration": 0.25})
    with pytest.raises(InputError, match="start 1 is of another scenario family: control periods"):
        simulate_batch([batch_start(scenarios[0], law), shorter])
    torque = batch_start(scenarios[1], "inverse-jacobian")
    with pytest.raises(InputError, match="command kind 'torque', start 0 has 'velocity'"):
        simulate_batch([batch_start(scenarios[0], law), torque])
    wrong = BatchStart(**{**start.__dict__, "q0": [0.0, 1.0]})
    with pytest.raises(InputError, match="batch start 0: .*q0") as err:
        simulate_batch([wrong])
    assert "\n" not in str(err.value)
    with pytest.raises(InputError, match="engine must be one of"):
        TorqueBatch([], engine="gpu")
    with pytest.raises(InputError, match="threads must be an integer >= 1"):
        TorqueBatch([], threads=0)
