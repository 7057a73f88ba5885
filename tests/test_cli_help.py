"""The CLI explains itself: every flag has help text and its default, ``--version``, close
matches for a mistyped robot name, no folder created that was not asked for."""

from __future__ import annotations

import argparse
import os

import pytest

import visadapt
from visadapt.cli import common as cli_common
from visadapt.cli import main as cli
from visadapt.cli import run as cli_run
from visadapt.cli.sweep import default_out


def _parsers(parser, path=("visadapt",)):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, (*path, name))


def _options():
    for path, parser in _parsers(cli.build_parser()):
        for action in parser._actions:
            if action.option_strings and not isinstance(action, argparse._HelpAction):
                yield path, parser, action


def test_the_parser_walk_finds_every_command_and_many_flags():
    paths = {p for p, _ in _parsers(cli.build_parser())}
    assert paths == {("visadapt",), ("visadapt", "paper"), ("visadapt", "run"),
                     ("visadapt", "sweep"), ("visadapt", "envelope"), ("visadapt", "bench"),
                     ("visadapt", "compare"), ("visadapt", "servo"),
                     ("visadapt", "warmup")}
    assert len(list(_options())) > 50


@pytest.mark.parametrize("path,action", [(p, a) for p, _, a in _options()],
                         ids=lambda v: " ".join(v) if isinstance(v, tuple) else v.option_strings[-1])
def test_every_flag_has_help_and_shows_its_default(path, action):
    flag = action.option_strings[-1]
    assert action.help and len(action.help) > 8, f"{' '.join(path)} {flag}: no help text"
    assert "``" not in action.help
    parser = dict(_parsers(cli.build_parser()))[path]
    text = parser.format_help()
    meaningful = action.default not in (None, False, argparse.SUPPRESS)
    if meaningful:
        # the default, as argparse formats it, is in the help of that flag
        formatter = parser._get_formatter()
        rendered = formatter._expand_help(action)
        assert "default" in rendered.lower(), f"{flag}: default {action.default!r} not shown"
        assert str(action.default) in rendered or "default:" in rendered, rendered
    assert flag in text


def test_top_level_help_is_plain_text_and_lists_the_commands(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "``" not in out and ":func:" not in out and ":class:" not in out
    for command in ("paper", "run", "sweep", "bench", "compare"):
        assert command in out


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"visadapt {visadapt.__version__}"


def test_defaults_in_help_are_the_parsed_defaults():
    args = cli.build_parser().parse_args(["sweep", "--robot", "panda"])
    assert (args.samples, args.seed, args.max_initial_error, args.mode) == (20, 0, 100.0, "robust")
    assert default_out("panda", "robust") == os.path.join("out", "sweep_panda_robust")
    assert default_out("/x/my_arm.urdf", "paper") == os.path.join("out", "sweep_my_arm_paper")
    sweep = dict(_parsers(cli.build_parser()))[("visadapt", "sweep")]
    assert "out/sweep_<robot>_<mode>" in sweep.format_help()


def test_robot_typo_suggests_the_close_match(capsys):
    rc = cli.main(["run", "--robot", "pnda", "--quiet", "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert "did you mean 'panda'?" in err
    assert "anymal" not in err and "talos" not in err  # not every example-robot-data name


def test_robot_typo_is_still_the_typed_error():
    from visadapt.model.catalog import UnknownRobotName

    with pytest.raises(UnknownRobotName) as exc:
        cli_run.load_robot_checked("ur55")
    assert "ur5" in exc.value.suggestions
    with pytest.raises(UnknownRobotName) as exc:
        cli_run.load_robot_checked("zzzzzz")
    assert exc.value.suggestions == () and "did you mean" not in str(exc.value)


def test_ee_frame_note_says_which_frame_and_why():
    robot = cli_run.load_robot_checked("panda")
    assert cli_run.ee_frame_note(robot, "panda", None) == (
        "end-effector frame 'panda_hand' (the tool frame known for 'panda')")
    assert "from --ee-frame" in cli_run.ee_frame_note(robot, "panda", "--ee-frame")
    robot = cli_run.load_robot_checked("paper_3dof")
    note = cli_run.ee_frame_note(robot, "no_such_default", None)
    assert f"'{robot.ee_frame}'" in note and "--ee-frame" in note


def test_html_paths_one_file_per_law():
    assert cli_run.html_paths("a/run.html", ["kinematic"]) == {"kinematic": "a/run.html"}
    paths = cli_run.html_paths("a/run.html", ["inverse-jacobian", "kinematic"])
    assert paths == {"inverse-jacobian": "a/run_inverse-jacobian.html",
                     "kinematic": "a/run_kinematic.html"}


def test_bench_json_into_a_missing_folder_fails_first_and_creates_nothing(tmp_path, capsys):
    target = tmp_path / "missing" / "deeper" / "x.json"
    rc = cli.main(["bench", "--quick", "--quiet", "--json", str(target)])
    assert rc == 2
    assert "does not exist" in capsys.readouterr().err
    assert not (tmp_path / "missing").exists()


def test_summary_table_columns_line_up():
    rows = [{"controller": name, "task_initial_error_px": 40.0, "initial_error_px": 0.0,
             "final_error_px": 0.1, "rms_error_last_5s_px": 0.2, "max_error_px": 3.0,
             "max_abs_torque": None if name == "kinematic" else [12.0, 321.9],
             "min_sigma_Jstar_hat": 500.0, "wall_time_s": 0.7, "status": "ok"}
            for name in ("inverse-jacobian", "transpose-jacobian", "kinematic")]
    lines = cli_common.summary_table(rows).splitlines()
    head = lines[0]
    # every row's "final" entry ends where its header ends
    end = head.index("final px") + len("final px")
    for line in lines[1:]:
        assert line[:end].endswith("0.100")
    assert "40.00" in lines[1] and "321.9" in lines[2] and "task" in head


def test_html_records_every_law(tmp_path, capsys):
    pytest.importorskip("meshcat")
    rc = cli.main(["run", "--robot", "paper_3dof", "--duration", "0.3", "--quiet", "--no-plots",
                   "--out", str(tmp_path / "o"), "--html", str(tmp_path / "anim.html")])
    out = capsys.readouterr().out
    assert rc == 0
    for law in ("inverse-jacobian", "transpose-jacobian", "kinematic"):
        page = tmp_path / f"anim_{law}.html"
        assert page.is_file() and f"animation ({law})" in out
        assert "visadapt-legend" in page.read_text(encoding="utf-8")
    assert not (tmp_path / "anim.html").exists()
    assert "end-effector frame" in out and "law mode robust, timing mode sampled" in out


def test_scenario_file_run_names_its_frame(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('[robot]\nname = "paper_3dof"\nee_frame = "tip"\n[run]\nduration = 0.2\n'
                    '[controller]\nkind = "kinematic"\n')
    assert cli.main(["run", "--scenario", str(path), "--quiet", "--no-plots", "--out",
                     str(tmp_path / "o")]) == 0
    assert "end-effector frame 'tip' (from the scenario file)" in capsys.readouterr().out
