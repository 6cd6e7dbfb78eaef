"""``postgrasp reach`` on the executors: the same records for any executor and worker count, a trial
store that survives Ctrl-C (a real subprocess and a real SIGINT) and resumes to the same numbers, an ETA
on a terminal (a real pseudo-terminal), and bad input refused in one line with nothing written."""

from __future__ import annotations

import fcntl
import json
import os
import re
import signal
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import numpy as np
import pytest

import postgrasp
from postgrasp.cli import main
from postgrasp.executors import TrialStore
from postgrasp.presets import preset
from postgrasp.reach import REACH_GROUP, reach_specs, run_reach, run_reach_chunk

SRC = str(Path(postgrasp.__file__).resolve().parent.parent)
TARGETS = [np.array(t, dtype=float) for t in ([4, -1], [-4, 1], [10, 5], [-15, -10])]
#: A table-plant run long enough (about 1 s) to be interrupted after its first chunks are saved.
LONG = ["reach", "--preset", "paper-2d", "--grid", "-10", "10", "10", "--trials", "30"]


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "postgrasp", *args]


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": SRC}


def _numbers(doc: dict) -> dict:
    """What a run computes (not how long it took, nor the command line)."""
    return {"summary": doc["summary"], "records": [{k: v for k, v in r.items() if k != "wall_s"} for r in doc["records"]]}


def _table(stdout: str) -> str:
    return re.sub(r"; [\d.]+ s$", "", stdout.strip())  # the last line ends with the run's wall time


def _no_wall(recs: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in recs]


def test_the_specs_keep_the_seed_streams_of_earlier_runs():
    """Trial k of a run draws from SeedSequence(seed, spawn_key=(k,)), i.e. SeedSequence(seed).spawn(n)[k]."""
    cfg = preset("paper-2d")
    specs = reach_specs(cfg, TARGETS, 3, 7)
    assert [s.key for s in specs] == [(k,) for k in range(12)]
    assert {s.group for s in specs} == {REACH_GROUP}
    spawned = np.random.SeedSequence(7).spawn(12)
    assert all(np.random.SeedSequence(s.seed, spawn_key=s.key).generate_state(1)[0] == spawned[k].generate_state(1)[0]
               for k, s in enumerate(specs))


def test_records_are_the_same_for_any_worker_count_and_chunking():
    cfg = preset("paper-2d")
    serial = _no_wall(run_reach(cfg, TARGETS, 3, 5))
    assert [(r["target"], r["trial"]) for r in serial] == [(list(t), i) for t in TARGETS for i in range(3)]
    assert _no_wall(run_reach(cfg, TARGETS, 3, 5, workers=2)) == serial
    specs = reach_specs(cfg, TARGETS, 3, 5)
    one_by_one = [run_reach_chunk([s])[0] for s in specs[::-1]][::-1]  # alone and in reverse order
    assert [{k: v for k, v in r.items() if k != "wall_s"} for r in one_by_one] == \
        [{k: v for k, v in r.items() if k not in ("trial", "wall_s")} for r in serial]


def test_on_the_mujoco_hand_records_do_not_depend_on_workers_or_on_which_trial_runs_first():
    pytest.importorskip("mujoco")
    from postgrasp.io.config import load_config

    cfg = load_config(Path(__file__).resolve().parents[1] / "examples" / "mujoco-2d-calibrated.toml")
    targets = TARGETS[:2]
    serial = _no_wall(run_reach(cfg, targets, 4, 0))  # 8 trials towards near targets: short
    assert _no_wall(run_reach(cfg, targets, 4, 0, workers=2)) == serial  # chunks of 2 on two processes
    specs = reach_specs(cfg, targets, 4, 0)
    last_first = [{k: v for k, v in r.items() if k != "wall_s"} for r in run_reach_chunk(specs[::-1])][::-1]
    assert last_first == [{k: v for k, v in r.items() if k not in ("trial", "wall_s")} for r in serial]


@pytest.mark.slow
def test_ray_gives_the_same_records():
    pytest.importorskip("ray")
    cfg = preset("paper-2d")
    assert _no_wall(run_reach(cfg, TARGETS[:2], 2, 1, workers=2, executor="ray")) == _no_wall(
        run_reach(cfg, TARGETS[:2], 2, 1))


def test_a_store_cut_short_resumes_to_the_same_records(tmp_path):
    cfg = preset("paper-2d")
    path = tmp_path / "trials.jsonl"
    specs = reach_specs(cfg, TARGETS, 3, 2)
    full = _no_wall(run_reach(cfg, TARGETS, 3, 2, store=TrialStore(path, specs)))
    lines = path.read_text().splitlines()
    assert len(lines) == 1 + len(specs)
    path.write_text("\n".join(lines[:6]) + "\n" + lines[6][:20])  # 5 trials kept, the 6th cut mid-line
    store = TrialStore(path, specs)
    assert len(store.done) == 5
    assert _no_wall(run_reach(cfg, TARGETS, 3, 2, store=store)) == full
    assert len(store.done) == len(specs)


def _wait_for_rows(proc, store: Path, rows: int, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if store.exists() and len(store.read_text().splitlines()) > rows:
            return
        if proc.poll() is not None:
            pytest.fail(f"reach ended (rc {proc.returncode}) before {rows} trials were saved")
        time.sleep(0.005)
    pytest.fail(f"no {rows} trials in {store} after {timeout} s")


@pytest.mark.slow  # three runs of postgrasp reach, two of them subprocesses: 2-6 s on 2 shared cores
def test_ctrl_c_keeps_the_finished_trials_and_the_rerun_gives_the_same_numbers(tmp_path, capsys):
    out = tmp_path / "r.json"
    store = tmp_path / "r.trials.jsonl"
    proc = subprocess.Popen(_cli(*LONG, "--out", str(out)), env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _wait_for_rows(proc, store, 1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    m = re.fullmatch(r"postgrasp reach: interrupted; (\d+) of 240 trials are saved in (\S+); "
                     r"rerun the same command to resume\n", err)
    assert m, err
    saved = int(m.group(1))
    assert 0 < saved < 240 and m.group(2) == str(store)
    assert len(store.read_text().splitlines()) == 1 + saved
    assert not out.exists()  # the results file is written only when the run is complete

    again = subprocess.run(_cli(*LONG, "--out", str(out)), env=_env(), capture_output=True, text=True, timeout=60,
                           check=False)
    assert again.returncode == 0, again.stderr
    assert f"reusing {saved} of 240 trials from {store}" in again.stderr

    whole = tmp_path / "whole.json"
    assert main([*LONG, "--out", str(whole), "--quiet"]) == 0
    assert _table(capsys.readouterr().out) == _table(again.stdout)
    assert _numbers(json.loads(out.read_text())) == _numbers(json.loads(whole.read_text()))


def test_the_progress_bar_shows_an_eta_on_a_terminal(tmp_path):
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a terminal 100 columns wide
    proc = subprocess.Popen(_cli("reach", "--preset", "paper-2d", "--target", "4", "-1", "--trials", "30"),
                            env=_env(), stdout=subprocess.DEVNULL, stderr=slave)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # the terminal closed with the process
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    assert proc.wait(timeout=60) == 0
    text = b"".join(chunks).decode("utf-8", "replace")
    # tqdm: "reach: 100%|████| 30/30 [00:00<00:00, 321.1trial/s]": elapsed<remaining, the rate
    assert re.search(r"reach: +100%\|.*\| 30/30 \[\d\d:\d\d<\d\d:\d\d, +[\d.]+trial/s\]", text), text


def _listing(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--executor", "dask"], "--executor = 'dask': must be one of local, ray"),
        (["--workers", "0"], "--workers = 0: must be >= 1"),
        (["--address", "auto"], "--address = 'auto': is for --executor ray"),
        (["--store", "{tmp}/a-file"], "--store = '{tmp}/a-file': exists and is not a folder"),
        (["--store", "{tmp}/other"], ("--store = '{tmp}/other': trials.jsonl holds trials of a different run; "
                                      "use another folder, or --fresh to start over")),
        (["--out", "{tmp}/r.csv"], "--out = '{tmp}/r.csv': must end in .json"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, extra, message):
    (tmp_path / "a-file").write_text("x")
    assert main(["reach", "--preset", "paper-2d", "--target", "1", "1", "--trials", "1", "--store",
                 str(tmp_path / "other"), "--quiet"]) == 0  # a store of other settings (--target 1 1)
    capsys.readouterr()
    before = _listing(tmp_path)
    argv = ["reach", "--preset", "paper-2d", "--target", "4", "-1", "--trials", "2", "--out", str(tmp_path / "r.json")]
    argv += [a.format(tmp=tmp_path) for a in extra]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err == f"postgrasp reach: error: {message.format(tmp=tmp_path)}\n"
    assert _listing(tmp_path) == before


def test_store_and_fresh(tmp_path, capsys):
    run = ["reach", "--preset", "paper-2d", "--target", "4", "-1", "--trials", "3", "--store", str(tmp_path / "s")]
    assert main(run) == 0
    first = _table(capsys.readouterr().out)
    assert main(run) == 0
    res = capsys.readouterr()
    assert f"reusing 3 of 3 trials from {tmp_path / 's' / 'trials.jsonl'}" in res.err
    assert _table(res.out) == first
    assert main([*run, "--fresh"]) == 0
    res = capsys.readouterr()
    assert "reusing" not in res.err and _table(res.out) == first
    assert len((tmp_path / "s" / "trials.jsonl").read_text().splitlines()) == 4
    assert main(["reach", "--load", str(tmp_path / "x.json"), "--store", str(tmp_path / "s")]) == 2
    assert capsys.readouterr().err.startswith("postgrasp reach: error: --store = ")


def test_the_store_next_to_out_is_replaced_with_it(tmp_path, capsys):
    out = tmp_path / "r.json"
    base = ["reach", "--preset", "paper-2d", "--target", "4", "-1", "--out", str(out), "--quiet"]
    assert main([*base, "--trials", "2"]) == 0
    assert main([*base, "--trials", "3"]) == 0  # other settings, the same --out: both replaced
    err = capsys.readouterr().err
    assert f"{tmp_path / 'r.trials.jsonl'} holds the trials of another run (of the r.json being replaced)" in err
    assert len(json.loads(out.read_text())["records"]) == 3
    assert len((tmp_path / "r.trials.jsonl").read_text().splitlines()) == 4
