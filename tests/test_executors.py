import json
import os
import signal
import subprocess
import sys
import time

import pytest

import postgrasp as pg
from postgrasp.executors import TrialStore, chunks_of, run_specs
from postgrasp.experiments import paper_protocol, run_trial


@pytest.fixture(scope="module")
def specs():
    return paper_protocol(repeats=1, seed=9, trials=3)


@pytest.fixture(scope="module")
def serial(specs):
    return [r.metrics for r in run_specs(specs)]


def test_lockstep_chunks_equal_single_trials(specs, serial):
    assert serial == [run_trial(s).metrics for s in specs]


def test_process_pool_is_bit_identical(specs, serial):
    assert [r.metrics for r in run_specs(specs, workers=2)] == serial


@pytest.mark.slow
def test_ray_is_bit_identical(specs, serial):
    pytest.importorskip("ray")
    assert [r.metrics for r in run_specs(specs, workers=2, executor="ray")] == serial


def test_chunks_share_planner_and_keep_order(specs):
    chunks = chunks_of(specs, range(len(specs)), size=4)
    assert sorted(i for c in chunks for i in c) == list(range(len(specs)))
    for c in chunks:
        assert len({(specs[i].task, specs[i].horizon) for i in c}) == 1 and c == sorted(c)


def test_store_resumes_after_an_interruption(tmp_path, specs, serial):
    path = tmp_path / "trials.jsonl"
    calls = []

    def stop_after_two(done, total):
        calls.append(done)
        if len(calls) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_specs(specs, store=TrialStore(path, specs), progress=stop_after_two)
    store = TrialStore(path, specs)
    saved = len(store.done)
    assert 0 < saved < len(specs)
    seen = []
    resumed = run_specs(specs, store=store, progress=lambda d, t: seen.append(d))
    assert [r.metrics for r in resumed] == serial
    assert seen[0] == saved  # resumed from the saved trials
    assert len(TrialStore(path, specs).done) == len(specs)


def test_store_ignores_a_cut_line_and_rejects_another_run(tmp_path, specs):
    path = tmp_path / "trials.jsonl"
    store = TrialStore(path, specs)
    store.add([(0, {"steps": 3})])
    with open(path, "a") as fh:
        fh.write('{"i": 1, "m": {"ste')  # killed mid-write
    assert TrialStore(path, specs).done == {0: {"steps": 3}}
    other = paper_protocol(repeats=1, seed=10, trials=3)
    with pytest.raises(pg.ConfigError, match="different run"):
        TrialStore(path, other)
    assert len(TrialStore(path, other, fresh=True).done) == 0


def test_bad_executor_options(specs):
    with pytest.raises(pg.ConfigError) as e:
        run_specs(specs, executor="dask")
    assert e.value.field == "--executor"
    with pytest.raises(pg.ConfigError) as e:
        run_specs(specs, workers=0)
    assert e.value.field == "--workers"


def _cli(*args):
    return [sys.executable, "-m", "postgrasp", *args]


@pytest.mark.slow
def test_reproduce_killed_then_resumed_matches_an_uninterrupted_run(tmp_path):
    full, cut = tmp_path / "full", tmp_path / "cut"
    args = ["reproduce", "--repeats", "4", "--quiet"]
    assert subprocess.run(_cli(*args, "--out", str(full)), capture_output=True, timeout=600).returncode == 0
    proc = subprocess.Popen(_cli(*args, "--out", str(cut)), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    store = cut / "trials.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline:
        if store.exists() and len(store.read_text().splitlines()) > 60:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    lines = len(store.read_text().splitlines())
    assert 1 < lines < 1 + 4 * 320
    assert not (cut / "results.json").exists()
    again = subprocess.run(_cli(*args, "--out", str(cut), "--workers", "2"), capture_output=True, timeout=600)
    assert again.returncode == 0, again.stderr
    a = json.loads((full / "results.json").read_text())
    b = json.loads((cut / "results.json").read_text())
    assert a == b


@pytest.mark.slow
def test_reproduce_sigint_saves_and_says_how_to_resume(tmp_path):
    out = tmp_path / "o"
    proc = subprocess.Popen(
        _cli("reproduce", "--repeats", "20", "--quiet", "--out", str(out)), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True,
    )
    store = out / "trials.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline and not (store.exists() and len(store.read_text().splitlines()) > 40):
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert "rerun the same command to resume" in err and "Traceback" not in err
    assert not (out / "results.json").exists()
