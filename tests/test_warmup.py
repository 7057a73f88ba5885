"""No compiling in the loop: the kernels load when the servo loop is built, start() takes
milliseconds, and a cold cache is reported."""

from __future__ import annotations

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


def test_start_and_update_compile_nothing_once_the_loop_is_built():
    """The kernels load when the loop is built; start() and update() then compile nothing
    (checked with Numba's compile events, not a clock: speed lives in the benchmarks)."""
    from numba.core import event

    robot, cam, q0, x0 = _rig()
    ServoLoop(robot, cam, "transpose-jacobian", target=x0 + 5.0)  # loads the kernels
    servo = ServoLoop(robot, cam, "transpose-jacobian", target=x0 + 5.0)
    assert servo.warm_seconds == 0.0  # loaded in this process already
    with event.install_recorder("numba:compile") as compiled:
        servo.start(q0, x0, t=0.0)
        cmd = servo.update(0.005, q0, np.zeros(3), x0)
    assert compiled.buffer == []
    assert cmd.kind == "torque" and np.all(np.isfinite(cmd.command))


def test_the_compile_check_above_sees_a_compile():
    """The recorder the test above relies on does record a kernel compiled on first call."""
    import numba
    from numba.core import event

    @numba.njit
    def fresh(x):
        return x + 1.0

    with event.install_recorder("numba:compile") as compiled:
        fresh(1.0)
    assert len(compiled.buffer) > 0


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
