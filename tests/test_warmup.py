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
    (checked with Numba's compiler-lock events, which a compile and a load from the cache
    both take, not a clock: speed lives in the benchmarks)."""
    from numba.core import event

    robot, cam, q0, x0 = _rig()
    ServoLoop(robot, cam, "transpose-jacobian", target=x0 + 5.0)  # loads the kernels
    servo = ServoLoop(robot, cam, "transpose-jacobian", target=x0 + 5.0)
    assert servo.warm_seconds == 0.0  # loaded in this process already
    with event.install_recorder("numba:compiler_lock") as compiled:
        servo.start(q0, x0, t=0.0)
        cmd = servo.update(0.005, q0, np.zeros(3), x0)
    assert compiled.buffer == []
    assert cmd.kind == "torque" and np.all(np.isfinite(cmd.command))


_BAND_ENTRY = """
import numpy as np
from numba.core import event
from visadapt import load_robot
from visadapt.experiments.scenarios.generic import arm_scenario

arm = load_robot("ur5")  # every joint of its start pose mid-range: the warm-up step skips the term
ctrl = arm_scenario(arm, duration=1.0).controller("kinematic")
ns = ctrl.null_space
q = np.zeros(arm.model.nq)
assert ns.limits and not ns.acting(q)
lo, hi = arm.model.lowerPositionLimit, arm.model.upperPositionLimit
q[1] = lo[1] + 0.01 * (hi[1] - lo[1])  # joint 2 in its band
assert ns.acting(q)
# a compile, or a load from the cache (which takes the compiler's lock but records no compile)
with event.install_recorder("numba:compiler_lock") as compiled:
    ns.fill(np.empty((2, arm.model.nv)), q, np.zeros(arm.model.nv))
print(len(compiled.buffer))
"""


@pytest.mark.slow
def test_a_joint_entering_its_limit_band_compiles_nothing():
    """The joint-limit term's kernel runs only once a joint is in its band; the controller
    loads it when it is built, so the first band entry inside a loop loads nothing (a fresh
    process: in this one another test may have loaded it already)."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _BAND_ENTRY], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split()[-1] == "0"


def test_the_compile_check_above_sees_a_compile():
    """The recorder the test above relies on does record a kernel compiled on first call."""
    import numba
    from numba.core import event

    @numba.njit
    def fresh(x):
        return x + 1.0

    with event.install_recorder("numba:compiler_lock") as compiled:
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
