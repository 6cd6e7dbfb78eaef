import json
import subprocess
import sys

import pytest
from extras import needs

from postgrasp.cli import main
from postgrasp.io import dump_config
from postgrasp.presets import paper_config


def run(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "postgrasp", *args], capture_output=True, text=True, cwd=cwd, timeout=300
    )


def test_reproduce_writes_everything(tmp_path):
    out = tmp_path / "res"
    p = run("reproduce", "--trials", "2", "--out", str(out), "--seed", "4")
    assert p.returncode == 0, p.stderr
    names = {f.name for f in out.iterdir()}
    assert names == {"results.json", "table2.md", "table3.md", "horizon.md", "fig1.png", "fig2.png", "trials.jsonl",
             "trials.csv", "results.csv"}
    doc = json.loads((out / "results.json").read_text())
    assert doc["repeats"] == 1 and doc["seed"] == 4 and doc["trials"] == 2
    assert doc["single_axis"][0]["final_error"]["sd"] == 0.0
    assert "Table 2" in p.stdout and "(0.50)" in p.stdout and "(3.70)" in p.stdout
    assert p.stderr == ""  # progress only on a terminal
    assert {oct(f.stat().st_mode & 0o777) for f in out.iterdir()} == {"0o644"}  # the umask (022 here), as open() gives
    assert doc["provenance"]["command"].startswith("postgrasp reproduce --trials 2")
    assert (out / "fig1.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulate_prints_steps_and_writes(tmp_path):
    js, png = tmp_path / "e.json", tmp_path / "e.png"
    p = run("simulate", "--preset", "paper-2d", "--target", "10", "5", "--seed", "1", "--out", str(js), "--plot", str(png))
    assert p.returncode == 0, p.stderr
    assert "success" in p.stdout
    doc = json.loads(js.read_text())
    assert doc["metrics"]["success"] and len(doc["actions"]) == doc["metrics"]["steps"]
    assert png.stat().st_size > 10000


def test_config_show_round_trips(tmp_path):
    p = run("config", "show", "paper-2d")
    assert p.returncode == 0
    f = tmp_path / "my.toml"
    f.write_text(p.stdout)
    q = run("simulate", "--config", str(f), "--target", "-10", "8")
    assert q.returncode == 0, q.stderr
    assert run("config", "check", str(f)).returncode == 0


BAD = dump_config(paper_config("2d"))


@pytest.mark.parametrize(
    "content, extra, needle",
    [
        (BAD.replace("[weights]\n", "[weights]\nfoo = 1\n"), ["--target", "1", "2"], "weights.foo"),
        (BAD.replace("    [0.4, -0.8],\n", "    [0.4],\n"), ["--target", "1", "2"], "effects.mu"),
        (BAD.replace("    [0.4, -0.8],\n", "    [nan, -0.8],\n"), ["--target", "1", "2"], "effects.mu"),
        (BAD.replace("step = 3.0", "step = inf"), ["--target", "1", "2"], "actions.step"),
        (BAD.replace("lower = 0.0\nupper = 90.0", "lower = 90.0\nupper = 0.0"), ["--target", "1", "2"], "motors.upper"),
        (BAD.replace("initial = [45.0,", "initial = [-5.0,"), ["--target", "1", "2"], "motors.initial[0]"),
        (BAD.replace("horizon = 3", "horizon = 0"), ["--target", "1", "2"], "planner.horizon"),
        (BAD.replace("pose = 1.0", "pose = -1.0"), ["--target", "1", "2"], "weights.pose"),
        (BAD, ["--target", "1", "2", "3"], "--target"),
        ("not = [toml", ["--target", "1", "2"], "config"),
        (BAD, ["--target", "1", "2", "--horizon", "0"], "--horizon"),
    ],
)
def test_bad_input_is_one_line_exit_2_no_output(tmp_path, content, extra, needle):
    f = tmp_path / "c.toml"
    f.write_text(content)
    out = tmp_path / "out.json"
    png = tmp_path / "out.png"
    p = run("simulate", "--config", str(f), *extra, "--out", str(out), "--plot", str(png))
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in p.stderr
    assert not out.exists() and not png.exists()
    assert f.read_text() == content  # nothing the user wrote is lost


@pytest.mark.parametrize(
    "args, needle",
    [
        (["reproduce", "--repeats", "0"], "--repeats"),
        (["reproduce", "--search", "magic"], "--search"),
        (["simulate", "--preset", "paper-3d", "--target", "1"], "preset"),
        (["simulate", "--config", "/nonexistent.toml", "--target", "1"], "no such file"),
        (["reproduce", "--repeats", "x"], "--repeats"),
    ],
)
def test_bad_arguments(args, needle, tmp_path):
    p = run(*args, "--out", str(tmp_path / "o")) if args[0] == "reproduce" else run(*args)
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and needle in p.stderr
    assert not (tmp_path / "o").exists()


def test_help_everywhere(capsys):
    for args in ([], ["reproduce"], ["simulate"], ["config"], ["config", "show"]):
        with pytest.raises(SystemExit) as e:
            main([*args, "--help"])
        assert e.value.code == 0
        assert "usage:" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("executor", [pytest.param(["--workers", "2"], id="local"),
                                      pytest.param(["--executor", "ray", "--workers", "2"], id="ray", marks=needs.ray)])
def test_reproduce_same_numbers_for_any_executor(tmp_path, executor):
    docs = []
    for extra in ([], executor):
        out = tmp_path / ("o" + "".join(extra))
        p = run("reproduce", "--repeats", "2", "--trials", "4", "--quiet", "--out", str(out), *extra)
        assert p.returncode == 0, p.stderr
        doc = json.loads((out / "results.json").read_text())
        assert doc.pop("provenance")["command"].endswith(" ".join(extra))  # the one field that differs
        docs.append(doc)
    assert docs[0] == docs[1]


def test_simulate_writes_an_mcap_log_that_log_summary_reads(tmp_path):
    pytest.importorskip("mcap")
    log = tmp_path / "ep.mcap"
    p = run("simulate", "--preset", "paper-2d", "--target", "10", "5", "--seed", "2", "--log", str(log))
    assert p.returncode == 0, p.stderr
    q = run("log", "summary", str(log))
    assert q.returncode == 0, q.stderr
    assert "success" in q.stdout and "simulate" in q.stdout
    bad = run("simulate", "--preset", "paper-2d", "--target", "10", "5", "--log", str(tmp_path / "x.txt"))
    assert bad.returncode == 2 and "--log" in bad.stderr and not (tmp_path / "x.txt").exists()


def test_a_closed_standard_output_is_one_line_exit_141_and_no_file(tmp_path):
    out = tmp_path / "cal.toml"
    proc = subprocess.Popen([sys.executable, "-m", "postgrasp", "calibrate", "--plant", "table", "--starts", "3",
                             "--quiet", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc.stdout.close()  # as `| head` does once it has its lines
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 141
    assert err.strip() == "postgrasp calibrate: stopped: its standard output was closed; write the output to a file"
    assert not out.exists()
