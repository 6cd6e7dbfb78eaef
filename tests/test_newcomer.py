"""A newcomer's mistakes (issue 11), each through the real CLI: exit 2, one stderr line, no traceback, nothing written.

Every command's bad output path runs in a subprocess (two at a time); the rest runs in-process through
:func:`postgrasp.cli.main`, which is what the subprocess runs.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import postgrasp
from postgrasp.cli import EXIT_CODES, build_parser, main
from postgrasp.cliutil import Outputs, Progress
from postgrasp.errors import ConfigError

SIM = ["simulate", "--preset", "paper-2d", "--target", "2", "1"]


def bad_output_cases(d: Path) -> list[tuple[list[str], str, list[Path]]]:
    """(arguments, the flag the line names, paths that must not exist afterwards), one per output of every command.

    ``d/afile`` is a regular file: a path inside it cannot be created; /proc cannot hold new files.
    """
    f = d / "afile"
    good = d / "good"
    return [
        (["reproduce", "--trials", "1", "--out", f"{f}/sub"], "--out", []),
        (["reproduce", "--trials", "1", "--out", str(f)], "--out", []),
        (["study", "horizon", "--horizons", "1", "--trials", "1", "--out", f"{f}/h"], "--out", []),
        ([*SIM, "--out", "/proc/x.json"], "--out", []),
        ([*SIM, "--out", f"{good}.json", "--plot", f"{f}/x.png"], "--plot", [Path(f"{good}.json")]),
        ([*SIM, "--plot", f"{good}.png", "--log", f"{f}/x.mcap"], "--log", [Path(f"{good}.png")]),
        ([*SIM, "--out", f"{good}.json", "--plot", f"{good}.json.png", "--log", f"{good}.json"], "--log",
         [Path(f"{good}.json")]),
        (["calibrate", "--plant", "table", "--starts", "1", "--out", f"{f}/t.toml"], "--out", []),
        (["calibrate", "--plant", "table", "--starts", "1", "--out", f"{good}.toml", "--json", "/proc/c.json"],
         "--json", [Path(f"{good}.toml")]),
        (["reach", "--preset", "paper-2d", "--target", "1", "1", "--trials", "1", "--out", f"{f}/r.json"], "--out", []),
        (["reach", "--preset", "paper-2d", "--target", "1", "1", "--trials", "1", "--out", f"{good}-r.json",
          "--plot", "/proc/r.png"], "--plot", [Path(f"{good}-r.json")]),
        (["render", "--out", f"{f}/g.png"], "--out", []),
        (["render", "--out", str(d)], "--out", []),  # a folder where a PNG goes
        (["render", "--markers", "--out", f"{f}/frames"], "--out", []),
        (["model", "export", f"{f}/hand.xml"], "file", []),
        (["log", "plot", str(d / "run.mcap"), "--out", f"{f}/run.png"], "--out", []),
        (["log", "export", str(d / "run.mcap"), "--csv", f"{f}/csv"], "--csv", []),
        (["track", "--camera", "0", "--intrinsics", str(d / "cam.toml"), "--out", f"{f}/p.jsonl"], "--out", []),
        (["camera", "calibrate", "--images", str(d), "--board", "charuco:7x5:0.03:0.022", "--out", f"{f}/c.toml"],
         "--out", []),
        (["camera", "board", "--out", f"{good}-board.png", "--markers", f"{f}/m.png"], "--markers",
         [Path(f"{good}-board.png")]),
        (["config", "show", "paper-2d", "--out", f"{f}/c.toml"], "--out", []),
        (["run", "--config", "examples/hand-emulated.toml", "--log", f"{f}/run.mcap"], "--log", []),
    ]


def _listing(d: Path) -> list[str]:
    return sorted(str(p.relative_to(d)) for p in d.rglob("*"))


def test_every_bad_output_path_is_one_line_exit_2_and_nothing_written(tmp_path):
    (tmp_path / "afile").write_text("a file\n")
    before = _listing(tmp_path)
    cases = bad_output_cases(tmp_path)
    # the postgrasp this test imports (the tree, or the wheel in .ci/run's core lane), not the tree's src/
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(postgrasp.__file__).resolve().parents[1]),
                                                        os.environ.get("PYTHONPATH", "")])}
    root = Path(__file__).parents[1]
    results = []
    for i in range(0, len(cases), 2):  # two at a time: the machine has two cores
        procs = [(c, subprocess.Popen([sys.executable, "-m", "postgrasp", *c[0]], cwd=root, env=env, text=True,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE)) for c in cases[i:i + 2]]
        for c, p in procs:
            out, err = p.communicate(timeout=120)
            results.append((c, p.returncode, out, err))
    for (args, flag, absent), _, out, err in results:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in err, (args, err)
        assert ": error: " in lines[0] and flag in lines[0], (args, lines[0])
        for p in absent:
            assert not p.exists(), (args, p)
    codes = {tuple(c[0]): rc for c, rc, _, _ in results}
    assert set(codes.values()) == {2}, codes
    assert _listing(tmp_path) == before  # nothing written, no temporary or probe file left


def test_outputs_are_all_or_nothing(tmp_path):
    (tmp_path / "afile").write_text("x")
    outs = Outputs()
    outs.add(tmp_path / "new" / "a.json", "{}")
    outs.add(tmp_path / "afile" / "b.png", b"png")  # cannot be written: afile is a file
    with pytest.raises(OSError):
        outs.commit()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]  # no a.json, no folder "new", no temp file


def test_outputs_refuse_one_path_for_two_flags(tmp_path):
    outs = Outputs()
    outs.file("--out", str(tmp_path / "x.json"), ".json")
    with pytest.raises(ConfigError, match="also the output of --out"):
        outs.file("--json", str(tmp_path / "x.json"), ".json")


def _main(argv, capsys):
    code = main(argv)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_files_get_the_umask_mode(tmp_path, capsys):
    old = os.umask(0o022)
    try:
        code, _, err = _main([*SIM, "--out", str(tmp_path / "e.json"), "--plot", str(tmp_path / "e.png")], capsys)
    finally:
        os.umask(old)
    assert code == 0, err
    assert {oct(p.stat().st_mode & 0o777) for p in tmp_path.iterdir()} == {"0o644"}


def test_simulate_failure_exits_1_and_warns_up_front(capsys):
    code, out, err = _main(["simulate", "--preset", "paper-2d", "--target", "1000", "1000"], capsys)
    assert code == 1
    assert "FAILED (max steps)" in out
    assert err.count("\n") == 1 and "warning: target tilt 1000° is out of reach" in err


def test_simulate_json_has_each_steps_plan_terms_and_provenance(tmp_path, capsys):
    js = tmp_path / "e.json"
    code, out, _ = _main([*SIM, "--seed", "3", "--out", str(js)], capsys)
    assert code == 0
    doc = json.loads(js.read_text())
    assert len(doc["plans"]) == doc["metrics"]["steps"]
    first = doc["plans"][0]
    assert len(first["sequence"]) == doc["horizon"] and first["sequence"][0] == doc["action_names"][0]
    assert abs(sum(first["terms"].values()) - first["cost"]) < 1e-9 * max(1.0, first["cost"])
    prov = doc["provenance"]
    assert prov["command"] == "postgrasp " + " ".join([*SIM, "--seed", "3", "--out", str(js)])
    assert prov["version"] and prov["config"]["actions"]["names"][0] == "a0"


def test_config_check_of_a_hand_config_points_to_hand_check(capsys):
    code, _, err = _main(["config", "check", "examples/hand-emulated.toml"], capsys)
    assert code == 2 and err.count("\n") == 1
    assert err.startswith("postgrasp config check: error: ") and "postgrasp hand check --config" in err


def test_wording(tmp_path, capsys):
    f = tmp_path / "c.toml"
    main(["config", "show", "tilt", "--out", str(f)])
    code, out, _ = _main(["config", "check", str(f)], capsys)
    assert code == 0 and "1 pose axis," in out and "11 actions" in out


def test_version_and_preset_names(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.startswith("postgrasp ")
    from postgrasp import paper_config, preset
    from postgrasp.io import dump_config

    same = {dump_config(c) for c in (preset("2d"), preset("paper-2d"), paper_config("paper-2d"), paper_config("2d"))}
    assert len(same) == 1
    code, out, _ = _main(["config", "show", "2d"], capsys)
    assert code == 0 and out == (_main(["config", "show", "paper-2d"], capsys)[1])


def _parsers(parser, name="postgrasp"):
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _parsers(sub, f"{name} {sub_name}")


def test_help_for_every_argument_with_its_default_and_the_exit_codes():
    for name, parser in _parsers(build_parser()):
        assert EXIT_CODES in (parser.epilog or ""), name
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)):
                continue
            where = f"{name} {'/'.join(action.option_strings) or action.dest}"
            assert action.help, f"{where} has no help"
            if action.default not in (None, False, [], argparse.SUPPRESS) and action.option_strings:
                assert "default" in action.help, f"{where}: the help does not say the default"
            if action.choices:
                assert all(str(c) in action.help or action.metavar is None for c in action.choices), where
    search = next(a for a in build_parser()._subparsers._group_actions[0].choices["reproduce"]._actions
                  if a.dest == "search")
    assert "exhaustive" in search.help and "branch_and_bound" in search.help and "dp" in search.help


def test_progress_shows_an_eta_and_is_quiet_off_a_terminal():
    buf = io.StringIO()
    p = Progress("reproduce", file=buf)
    for i in range(11):
        p(i, 10)
    assert "reproduce" in buf.getvalue() and "10/10" in buf.getvalue() and "<" in buf.getvalue()  # elapsed<remaining
    assert not Progress("x").enabled or sys.stderr.isatty()


def test_a_rerun_says_how_many_trials_it_reused(tmp_path, monkeypatch, capsys):
    out = str(tmp_path / "r")
    assert main(["reproduce", "--trials", "1", "--out", out]) == 0
    capsys.readouterr()
    assert main(["reproduce", "--trials", "1", "--out", out]) == 0
    cap = capsys.readouterr()
    assert "reusing 16 of 16 trials from" in cap.err and "--fresh starts over" in cap.err
    assert "16 trials (16 of them reused from" in cap.out


def test_log_summary_of_a_0_step_log_has_no_warning_and_no_nan(tmp_path, capsys):
    import warnings

    pytest.importorskip("mcap")
    from postgrasp.io.mcap import EpisodeLogger
    from postgrasp.presets import paper_config

    log = tmp_path / "zero.mcap"
    cfg = paper_config("2d")
    logger = EpisodeLogger(log, cfg, [5.0, 1.0], source="run")
    logger.observation(0, [0.0, 0.0], [45.0] * 5)
    logger.timing(0, {"read": 0.3, "overhead": 0.8})  # stopped before the first plan (a watchdog, say)
    logger.finish("watchdog", "no valid pose for 200 ms")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        code, out, err = _main(["log", "summary", str(log)], capsys)
    assert code == 0, err
    assert "stop: watchdog: no valid pose" in out
    assert "nan" not in out and "steps 0," in out and "plan median" not in out and "loop overhead median 0.80 ms" in out
