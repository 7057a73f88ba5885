"""The ``visadapt`` command's process (visadapt.cli.main.command): it ends with main's exit
code, its output complete and the exit handlers run."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

SRC = str(Path(__file__).resolve().parents[1] / "src")

_RUN = ("import atexit, sys\n"
        "atexit.register(lambda: print('exit handler ran', flush=True))\n"
        "sys.argv = ['visadapt', 'paper', '--q0', '1,2', '--out', sys.argv[1]]\n"
        "print('x' * 100000, end='')\n"  # buffered output, flushed before the process ends
        "from visadapt.cli.main import command\n"
        "command()\n")


def test_the_command_ends_with_mains_code_its_output_and_exit_handlers(tmp_path):
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    out = subprocess.run([sys.executable, "-c", _RUN, str(tmp_path / "o")], env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2  # bad input (visadapt.cli.outcome)
    assert "--q0: expected 3 comma-separated numbers, got 2" in out.stderr
    assert out.stdout.startswith("x" * 100000) and out.stdout.endswith("exit handler ran\n")
