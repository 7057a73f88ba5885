"""No compiling in the loop: the kernels load when the servo loop is built, start() takes
milliseconds, and a cold cache is reported."""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest

from visadapt import PinholeCamera, load_robot
from visadapt.servo import LawSetup, ServoLoop
from visadapt.servo import warmup as wu

pytest.importorskip("numba")


def _rig():
    robot = load_robot("paper_3dof")
    q0 = np.array([1.0, 0.8, -1.0])
    p0 = robot.feature_positions(q0)[0]
    cam = PinholeCamera.look_at(eye=p0 + [1.5, 0.4, 0.6], target=p0, fx=800)
    return robot, cam, q0, cam.project(robot.feature_positions(q0)).ravel()


def test_start_takes_milliseconds_once_the_loop_is_built():
    robot, cam, q0, x0 = _rig()
    ServoLoop(robot, cam, "transpose-jacobian", target=x0 + 5.0)  # loads the kernels
    servo = ServoLoop(robot, cam, "transpose-jacobian", target=x0 + 5.0)
    assert servo.warm_seconds == 0.0  # loaded in this process already
    t0 = time.perf_counter()
    servo.start(q0, x0, t=0.0)
    assert time.perf_counter() - t0 < 0.25  # 10-30 ms measured on a loaded machine


def test_a_cold_cache_is_reported(monkeypatch):
    robot, cam, q0, x0 = _rig()
    setup = LawSetup.nominal(robot, cam, "kinematic", mode="paper")
    monkeypatch.setattr(wu, "_WARM", set())
    files = iter([set(), {"kernel.nbi"}])
    monkeypatch.setattr(wu, "_cache_files", lambda: next(files))
    with pytest.warns(wu.CompileWarning, match="run 'visadapt warmup'"):
        _, did = wu.warm_law(setup, "kinematic", setup.target(x0, 2), 0.001, q0, x0)
    assert did
    files = iter([{"a"}, {"a"}])
    monkeypatch.setattr(wu, "_WARM", set())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert wu.warm_law(setup, "kinematic", setup.target(x0, 2), 0.001, q0, x0)[1] is False


def test_cache_files_sees_the_files_in_sub_folders(tmp_path, monkeypatch):
    import numba

    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))
    (tmp_path / "kernels-abc" / "law").mkdir(parents=True)
    before = wu._cache_files()
    (tmp_path / "kernels-abc" / "law" / "stage.nbi").write_bytes(b"")
    assert wu._cache_files() - before == {str(tmp_path / "kernels-abc" / "law" / "stage.nbi")}
