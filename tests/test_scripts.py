"""The example scripts and the example scenario file run headless (short durations)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from visadapt.scenarios.config import load_scenario_file

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize("script, args", [
    ("paper_3dof.py", ["--duration", "1"]),
    ("panda.py", ["--duration", "1", "--points", "1"]),
    ("bench.py", ["--quick", "--quiet"]),
])
def test_script_runs(tmp_path, script, args):
    extra = ["--out", str(tmp_path / "out")] if script != "bench.py" else ["--json", str(tmp_path / "b.json")]
    env = dict(os.environ, MPLBACKEND="Agg")
    out = subprocess.run([sys.executable, os.path.join(ROOT, "scripts", script), *args, *extra],
                         capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    if script == "bench.py":
        assert (tmp_path / "b.json").exists()
    else:
        assert "inverse-jacobian" in out.stdout


def test_example_scenario_file_loads():
    sc, opts = load_scenario_file(os.path.join(ROOT, "examples", "panda.toml"))
    assert sc.robot.name == "panda" and opts["controllers"] == ["kinematic"]
    assert sc.camera.width == 640 and sc.duration == 20.0
