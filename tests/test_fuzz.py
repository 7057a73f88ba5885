"""Seeded fuzz of everything a user types or hands in (issue 13): scenario files (hand-written
adversarial TOML, byte mutations and value mutations of the example), URDF texts, CLI flags and
damaged result files. Each case must end in a result or a typed one-line error
(:class:`visadapt.errors.VisadaptError`; bad flags too): never a traceback.

Everything runs in-process and builds no simulation (about 20 s for the whole catalogue). The
cases are seeded; only the damaged-file cases vary a little from run to run (the intact file
they damage carries a fresh run id and zip timestamps).
"""

from __future__ import annotations

import io
import os
import random
import warnings

import numpy as np
import pytest

from visadapt.errors import VisadaptError
from visadapt.experiments.scenarios.config import SCHEMA, load_scenario_file, scenario_from_dict
from visadapt.model.robot import load_robot

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SEED = 13
MAX_MESSAGE = 3000

_example = open(os.path.join(ROOT, "examples", "panda.toml"), encoding="utf-8").read()
#: the example on the paper arm (fast to build), the q0 line dropped (it has 7 angles)
BASE_TOML = "\n".join(line for line in _example.replace('name = "panda"', 'name = "paper_3dof"')
                      .splitlines() if not line.startswith("q0"))

ADVERSARIAL_VALUES = [
    "abc", "", "x" * 100_000, "\0", "../../etc/passwd", "/etc/passwd", -1, 0, 1, 2**63, 2**64 + 1,
    -(2**70), 1e308, -1e308, 1e-320, float("nan"), float("inf"), True, False, [], [[]], [1, 2],
    [1, 2, 3], [[1, 2, 3]], [[1, 2], [3]], [[1, 2, 3], [4, 5, 6], [7, 8, 9]], ["x"], [None],
    {"a": 1}, {}, [[[[1]]]], ["panda", 3], [1e308] * 3, [float("nan")] * 3, list(range(100)),
    [[0.0, 0.0, 0.1]] * 9, "generic", "declared", "known", "all", "kinematic", "paper", "circle",
    "ellipse", "minimum-jerk", 0.5, 1e9, -1e-9, 3.0,
]

HANDWRITTEN = [
    b"", b"\xff\xfe\x00garbage", b"\xef\xbb\xbf[robot]\nname='paper_3dof'\n", b"[robot\n",
    b"[robot]\nname = 'paper_3dof'\nname = 'ur5'\n", b"robot = 5\n", b"[[robot]]\nname='paper_3dof'\n",
    b"[robot]\nname = 'paper_3dof'\n[run]\nduration = 1e999\n",
    b"[robot]\nname = 'paper_3dof'\n[run]\nduration = 99999999999999999999999\n",
    b"[robot]\nname = 'paper_3dof'\nfeatures = " + b"[" * 5000 + b"]" * 5000 + b"\n",
    b"[robot]\nname = '" + b"a" * 60_000 + b"'\n", b"[robot]\nname = 'paper_3dof\0'\n",
    b"[robot]\nurdf = '/etc/passwd'\n", b"[robot]\nurdf = '../../../etc/passwd'\n",
    b"[robot]\nurdf = 'nope.urdf'\n", b"[robot]\nname = 'paper_3dof'\n[camera]\nrotation = [[1,0,0],[0,1,0]]\n",
    b"[robot]\nname = 'paper_3dof'\n[camera]\nrotation = [[2,0,0],[0,1,0],[0,0,1]]\n",
    b"[robot]\nname = 'paper_3dof'\n[camera]\neye = [0,0,0]\ntarget = [0,0,0]\n",
    b"[robot]\nname = 'paper_3dof'\n[camera]\neye = [0,0,0.5]\n",
    b"[robot]\nname = 'paper_3dof'\n[camera]\nwidth = 1\nheight = 1\n",
    b"[robot]\nname = 'paper_3dof'\n[trajectory]\ntype = 'minimum-jerk'\ngoal = [1e9, 1e9]\n",
    b"[robot]\nname = 'paper_3dof'\n[trajectory]\nradius = 1e6\n",
    b"[robot]\nname = 'paper_3dof'\n[run]\ncontrol_period = 0.001\nintegrator_step = 0.0003\n",
    b"[robot]\nname = 'paper_3dof'\n[run]\ncontrol_period = 1e-9\n",
    b"[robot]\nname = 'paper_3dof'\n[run]\nintegrator_step = 1e-9\n",
    b"[robot]\nname = 'paper_3dof'\n[controller.gains]\nK = [[1,2],[3,4]]\n",
    b"[robot]\nname = 'paper_3dof'\n[controller.gains]\nGamma_z = [[1]]\n",
    b"[robot]\nname = 'paper_3dof'\n[controller]\ngains = 5\n",
    b"[robot]\nname = 'paper_3dof'\n[unknowns]\ncamera = 'declared'\nknown_b = [0, 1, 2]\n",
    b"[robot]\nname = 'paper_3dof'\n[unknowns]\ncamera = 'declared'\nrotation_known = 'yes'\n",
    b"[robot]\nname = 'paper_3dof'\n[unknowns]\nkinematics = []\n",
    b"[robot]\nname = 'paper_3dof'\nlock = ['joint1', 'joint2']\n",
    b"[robot]\nname = 'paper_3dof'\nee_frame = 'universe'\n",
    b"[robot]\nname = 'paper_3dof'\nq0 = [1e9, 0, 0]\n",
    b"[robot]\nname = 'paper_3dof'\nfeatures = [[0,0,0]]\n[camera]\ndistance = 1e-9\n",
    b"[robot]\nname = 'paper_3dof'\npackage_dirs = ['/']\n",
    b"[robot]\nname = 'paper_3dof'\n[estimates]\nseed = 18446744073709551616\n",
    b"[robot]\nname = 'paper_3dof'\n[estimates]\nintrinsics_error = 50\n",
    b"[robot]\nname = 'paper_3dof'\n[run]\nout = '.'\n",
    b"\n".join(b"k%d = %d" % (i, i) for i in range(2000)),
]


def _with(section, key, value) -> dict:
    cfg = {"robot": {"name": "paper_3dof"}}
    cfg.setdefault(section, {})[key] = value
    return cfg


#: the tracebacks issue 13 reported, as regression cases (each must now be a typed error)
ISSUE_CASES = [
    _with("robot", "features", "abc"), _with("robot", "features", [[0, 0, 0], [1, 2]]),
    _with("camera", "rotation", "abc"), _with("trajectory", "center", [1.0, 2.0, 3.0]),
    _with("estimates", "seed", "abc"), _with("estimates", "seed", -1),
    {**_with("unknowns", "camera", "declared"), "unknowns": {"camera": "declared", "known_b": ["x"]}},
    _with("controller", "gains", {"alpha": "abc"}), _with("controller", "gains", {"alpha": [1, 2]}),
    _with("controller", "gains", {"K": "abc"}), _with("robot", "package_dirs", 5),
    _with("robot", "lock", float("nan")), _with("run", "duration", 2**64), _with("estimates", "seed", 2**64),
    _with("run", "out", 5), _with("run", "out", "/etc"), _with("run", "out", "../../x"),
    _with("run", "duration", 1e9), _with("run", "integrator_step", 1e-9),
    _with("robot", "features", [[0.0, 0.0, 0.1]] * 200), {"robot": {"name": "x" * 50_000_000}},
]
ISSUE_FLAGS = [["run", "--robot", "ur5", "--seed", "-1"], ["run", "--robot", "ur5", "--sensor-seed", "-1"],
               ["run", "--robot", "ur5", "--duration", "0"], ["paper", "--duration", "nan"]]


def _mutate_bytes(rng: random.Random, data: bytes) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op = rng.random()
        i = rng.randrange(len(b) + 1)
        if op < 0.35 and b:
            b[min(i, len(b) - 1)] = rng.randrange(256)
        elif op < 0.65:
            b[i:i] = rng.choice([b"[", b"]", b"=", b"\"", b"'", b"\n", b",", b"0", b"-", b"e9",
                                 b"nan", b"\xff", b"\x00", b"{", b"}", b"."])
        elif b:
            del b[i:i + rng.randint(1, 12)]
    return bytes(b)


def _base_dict() -> dict:
    import tomllib

    return tomllib.loads(BASE_TOML)


def _mutate_value(rng: random.Random) -> dict:
    cfg = _base_dict()
    for _ in range(rng.randint(1, 2)):
        section = rng.choice(sorted(SCHEMA))
        keys = sorted(SCHEMA[section]) + ["bogus"]
        key = rng.choice(keys)
        table = cfg.setdefault(section, {})
        if not isinstance(table, dict):
            continue
        if section == "robot" and key in ("name", "urdf"):
            table.pop("name", None)
        value = rng.choice(ADVERSARIAL_VALUES)
        if rng.random() < 0.1:
            cfg[section] = value  # the whole section replaced
        else:
            table[key] = value
    return cfg


def _urdf_base() -> str:
    from test_intake import chain_urdf

    return chain_urdf(n=3)


URDF_VALUES = ["nan", "inf", "-1", "1e999", "abc", "", "0 0", "0 0 0", "1 2 3 4", "${pi}", "$(find x)",
               "package://../x.stl", "1e-320", "-0"]


def _mutate_urdf(rng: random.Random, text: str) -> str:
    import re

    attrs = list(re.finditer(r'(\w+)="([^"]*)"', text))
    for _ in range(rng.randint(1, 3)):
        m = rng.choice(attrs)
        new = rng.choice(URDF_VALUES + ["l0", "l1", "base", "tip", "j0", "fixed", "floating", "planar",
                                        "prismatic", "continuous", "bogus"])
        text = text[:m.start(2)] + new + text[m.end(2):]
        attrs = list(re.finditer(r'(\w+)="([^"]*)"', text))
    if rng.random() < 0.2:  # drop or duplicate an element
        tags = list(re.finditer(r"<(link|joint)[^>]*?(/>|>.*?</\1>)", text))
        m = rng.choice(tags)
        text = text[:m.start()] + (m.group(0) * 2 if rng.random() < 0.5 else "") + text[m.end():]
    return text


CLI_FLAGS = ["--duration", "--seed", "--sensor-seed", "--noise-px", "--camera-hz", "--latency-frames",
             "--decimate", "--features", "--out", "--html", "--q0", "--d-c-hat", "--strict", "--lock",
             "--controller", "--mode", "--package-dirs", "--velocity", "--meshcat-host"]
CLI_VALUES = ["-1", "0", "1", "nan", "inf", "-inf", "1e999", "abc", "", "3", "1,2,3", "1,2", "0,0,0.1;1,2",
              "100000", "99999999999999999999999", "-0", "x" * 5000, "/", "kinematic", "paper"]


def _cli_case(rng: random.Random) -> list[str]:
    argv = [rng.choice(["run", "paper", "sweep", "bench"])]
    for _ in range(rng.randint(1, 4)):
        argv += [rng.choice(CLI_FLAGS), rng.choice(CLI_VALUES)]
    return argv


def catalogue() -> list[tuple[str, object]]:
    rng = random.Random(SEED)
    cases = [("toml", data) for data in HANDWRITTEN]
    cases += [("dict", c) for c in ISSUE_CASES] + [("cli", a) for a in ISSUE_FLAGS]
    cases += [("toml", _mutate_bytes(rng, BASE_TOML.encode())) for _ in range(160)]
    cases += [("dict", _mutate_value(rng)) for _ in range(200)]
    base = _urdf_base()
    cases += [("urdf", _mutate_urdf(rng, base)) for _ in range(120)]
    cases += [("cli", _cli_case(rng)) for _ in range(100)]
    cases += [("npz", rng.randrange(2**32)) for _ in range(30)]
    return cases


def _run_case(kind, case, tmp_path):
    if kind == "toml":
        path = tmp_path / "s.toml"
        path.write_bytes(case)
        load_scenario_file(str(path))
    elif kind == "dict":
        scenario_from_dict(case, base_dir=str(tmp_path))
    elif kind == "urdf":
        path = tmp_path / "arm.urdf"
        path.write_text(case, encoding="utf-8")
        robot = load_robot(str(path), ee_frame="tip")
        robot.inertia_problem  # noqa: B018  (evaluated for its checks)
    elif kind == "cli":
        _cli(case, tmp_path)
    else:
        _damaged_npz(case, tmp_path)


def _cli(argv, tmp_path):
    """Parse the flags and run every check that comes before a simulation."""
    from visadapt.cli.args import check_html
    from visadapt.cli.main import build_parser
    from visadapt.cli.outputs import check_path
    from visadapt.experiments.scenarios.points import feature_points

    err = io.StringIO()
    import contextlib

    with contextlib.redirect_stderr(err):
        args = build_parser().parse_args(argv)  # a bad flag: InputError (one line, exit 2)
    if getattr(args, "features", None):
        feature_points(args.features)
    if getattr(args, "out", None):
        check_path(args.out)
    if getattr(args, "html", None):
        check_html(args.html)


_RESULT = {}


def _damaged_npz(seed, tmp_path):
    from visadapt.sim import SimulationResult, load

    if "bytes" not in _RESULT:
        from visadapt.experiments.scenarios.base import run
        from visadapt.experiments.scenarios.paper import paper_scenario

        res = run(paper_scenario(duration=0.2), "kinematic")
        folder = res.save(str(tmp_path / "good"), compact=True)
        _RESULT["bytes"] = open(os.path.join(folder, "result.npz"), "rb").read()
    rng = random.Random(seed)
    data = bytearray(_RESULT["bytes"])
    if rng.random() < 0.5:
        data = data[: rng.randrange(len(data))]
    else:
        for _ in range(rng.randint(1, 20)):
            data[rng.randrange(len(data))] = rng.randrange(256)
    folder = tmp_path / "bad"
    folder.mkdir(exist_ok=True)
    (folder / "result.npz").write_bytes(bytes(data))
    back = load(str(folder))
    assert isinstance(back, SimulationResult)


def test_fuzz_catalogue_has_no_traceback(tmp_path):
    cases = catalogue()
    assert len(cases) >= 500
    outcomes = {"ok": 0, "typed": 0}
    failures, typed = [], set()
    for i, (kind, case) in enumerate(cases):
        sub = tmp_path / str(i)
        sub.mkdir()
        try:
            with warnings.catch_warnings(), np.errstate(all="ignore"):
                warnings.simplefilter("ignore")
                _run_case(kind, case, sub)
            outcomes["ok"] += 1
        except VisadaptError as exc:
            msg = str(exc)
            if len(msg) > MAX_MESSAGE or "\n" in msg.strip():
                failures.append((i, kind, f"message of {len(msg)} chars / lines: {msg[:200]!r}"))
            outcomes["typed"] += 1
            typed.add(i)
        except Exception as exc:  # a traceback for the user
            failures.append((i, kind, f"{type(exc).__name__}: {str(exc)[:300]} <- {str(case)[:200]!r}"))
    print(f"fuzz: {len(cases)} cases, {outcomes}")
    assert not failures, "\n".join(map(str, failures[:20])) + f"\n({len(failures)} failures)"
    assert outcomes["typed"] > 0.5 * len(cases)  # the catalogue does probe the checks
    issue = range(len(HANDWRITTEN), len(HANDWRITTEN) + len(ISSUE_CASES) + len(ISSUE_FLAGS))
    assert set(issue) <= typed, [cases[i] for i in issue if i not in typed]  # each a typed error


if __name__ == "__main__":  # pragma: no cover
    import sys
    import tempfile


    sys.exit(pytest.main([__file__, "-q", "-s", "--basetemp", tempfile.mkdtemp()]))
