"""The example scripts and the example scenario file run headless (short durations)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from visadapt.experiments.scenarios.config import load_scenario_file

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize("script, args", [
    ("paper_3dof.py", ["--duration", "1"]),
    ("panda.py", ["--duration", "1", "--points", "1"]),
    ("bench.py", ["--help"]),  # the bench itself: test_bench.py's --quick run, in-process
])
def test_script_runs(tmp_path, script, args):
    extra = ["--out", str(tmp_path / "out")] if script != "bench.py" else []
    env = dict(os.environ, MPLBACKEND="Agg")
    out = subprocess.run([sys.executable, os.path.join(ROOT, "scripts", script), *args, *extra],
                         capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    if script == "bench.py":
        assert "--quick" in out.stdout and "--json" in out.stdout
    else:
        assert "inverse-jacobian" in out.stdout


def test_example_scenario_file_loads():
    sc, opts = load_scenario_file(os.path.join(ROOT, "examples", "panda.toml"))
    assert sc.robot.name == "panda" and opts["controllers"] == ["kinematic"]
    assert sc.camera.width == 640 and sc.duration == 20.0


def test_step_profile_reports_its_parts():
    """scripts/step_profile.py (the README's breakdown) runs, counts allocations in its child
    process, and its parts are each smaller than the whole step; without Numba (an optional
    extra) it says what it needs in one line instead."""
    import re

    out = subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "step_profile.py"),
                          "--robot", "paper_3dof", "--repeats", "1"], capture_output=True, text=True, timeout=300,
                         env=dict(os.environ, MPLBACKEND="Agg"))
    if not __import__("visadapt._numerics.jit", fromlist=["jit"]).numba_available():
        assert out.returncode == 2 and "needs Numba" in out.stderr, out.stderr[-2000:]
        assert "Traceback" not in out.stderr
        return
    assert out.returncode == 0, out.stderr[-2000:]
    assert int(re.search(r"(\d+) arrays allocated per step", out.stdout).group(1)) > 0
    us = dict(re.findall(r"^\s+(.+?)\s+([\d.]+) us$", out.stdout, flags=re.M))
    step = float(us.pop("public step"))
    assert len(us) == 10 and all(0.0 < float(v) < step for v in us.values()), out.stdout
    assert re.search(r"one small array allocated and freed in a compiled kernel: \d+ ns", out.stdout)
    assert int(re.search(r"numpy backend: (\d+) Python-level calls per step", out.stdout).group(1)) > 50
    assert "first compiled controller" in out.stdout
