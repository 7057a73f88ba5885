"""The loop's own options (:mod:`visadapt.runtime.options`): one owner, set where they act,
read from a scenario file's ``[loop]`` table."""

from __future__ import annotations

import dataclasses

import pytest

from visadapt.errors import InvalidGain, ScenarioError
from visadapt.experiments.scenarios.config import scenario_from_dict
from visadapt.laws import Robustness
from visadapt.runtime.options import LoopOptions

LOOP_FIELDS = {"predict_image", "observer_tau", "observer_bias", "torque_stop", "governor"}


def test_the_loop_options_have_one_owner():
    assert {f.name for f in dataclasses.fields(LoopOptions)} == LOOP_FIELDS
    assert not LOOP_FIELDS & {f.name for f in dataclasses.fields(Robustness)}


def test_paper_loop_is_all_off_and_robust_loop_compensates():
    assert LoopOptions() == LoopOptions(False, 0.0, False, 0.0, 0.0)
    rb = LoopOptions.robust()
    assert rb.predict_image and rb.observer_bias and rb.observer_tau == 0.05
    assert rb.torque_stop == 10.0 and rb.governor == 0.0
    assert LoopOptions.robust(governor=0.9).governor == 0.9
    with pytest.raises(InvalidGain, match="governor"):
        LoopOptions.robust(governor=1.0)
    with pytest.raises(InvalidGain, match="torque_stop"):
        LoopOptions(torque_stop=-1.0)


def _scenario(**tables):
    cfg = {"robot": {"name": "paper_3dof"}, "run": {"duration": 1.0}, **tables}
    return scenario_from_dict(cfg)[0]


def test_a_scenario_file_sets_the_loop_in_its_loop_table():
    assert _scenario().loop_options == LoopOptions.robust()
    sc = _scenario(loop={"predict_image": False, "governor": 0.5, "torque_stop": 0})
    assert sc.loop_options == LoopOptions.robust(predict_image=False, governor=0.5, torque_stop=0.0)
    paper = _scenario(controller={"mode": "paper"})
    assert paper.loop_options == LoopOptions()


@pytest.mark.parametrize("tables,match", [
    ({"controller": {"observer_tau": 0.1}}, r"'controller.observer_tau'.*\[loop\]"),
    ({"run": {"governor": 0.5}}, r"'run.governor'.*\[loop\]"),
    ({"loop": {"governor": 1.0}}, r"'loop.governor'.*\[0, 1\)"),
    ({"loop": {"observer_tau": -1}}, r"'loop.observer_tau'.*>= 0"),
    ({"loop": {"predict_image": 1}}, r"'loop.predict_image'.*true or false"),
    ({"loop": {"damping_rel": 0.1}}, r"'loop.damping_rel'.*unknown key"),
    ({"controller": {"mode": "paper"}, "loop": {"predict_image": True}}, r"paper mode"),
])
def test_a_loop_key_in_the_wrong_place_or_mode_is_a_one_line_error(tables, match):
    with pytest.raises(ScenarioError, match=match) as exc:
        _scenario(**tables)
    assert "\n" not in str(exc.value)
