import json
import os
import signal
import subprocess
import sys
import time

import pytest

import postgrasp as pg
from postgrasp.executors import TrialStore, chunks_of, run_specs, settings_signature, signature
from postgrasp.experiments import paper_protocol, run_trial
from postgrasp.trials import source_hash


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
    assert isinstance(e.value, pg.InputError) and e.value.field == "executor"  # the CLI says --executor
    with pytest.raises(pg.ConfigError) as e:
        run_specs(specs, workers=0)
    assert e.value.field == "workers"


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
    a.pop("provenance"), b.pop("provenance")  # the command lines differ (--out, --workers)
    assert a == b


@pytest.mark.slow
def test_reproduce_sigint_saves_and_says_how_to_resume(tmp_path):
    out = tmp_path / "o"
    proc = subprocess.Popen(
        _cli("reproduce", "--repeats", "20", "--quiet", "--out", str(out)), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True,
        # SIGINT as a terminal delivers it, also when the tests run in the background (which inherits it ignored)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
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


USER_CONFIG = """
name = "three-finger"

[actions]
step = 2.0
motors = ["a", "b", "c"]
names = ["hold", "a+", "b+", "a-", "b-", "c+", "c-"]
sigma = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]

[effects]
axes = ["tilt", "rotation"]
mu = [[0, 0], [0.6, -0.2], [0.3, 0.7], [-0.6, 0.2], [-0.3, -0.7], [0.5, 0.5], [-0.5, -0.5]]

[motors]
lower = 10.0
upper = 70.0
initial = [40.0, 40.0, 40.0]
margin = 4.0

[weights]
pose = 1.0
magnitude = 0.1
limit = 20.0
stability = 5.0
switching = 0.3

[task]
initial_pose = [0.0, 0.0]
threshold = 0.8
max_steps = 40

[planner]
horizon = 2
search = "branch_and_bound"

[plant]
kind = "table"
effect_error = 0.2
noise_sd = 0.15
"""


def test_a_user_config_through_the_process_pool_equals_serial(tmp_path):
    from postgrasp.io.config import load_config
    from postgrasp.trials import config_trials

    path = tmp_path / "mine.toml"
    path.write_text(USER_CONFIG)
    cfg = load_config(path)
    specs = config_trials(cfg, [(6.0, 2.0), (-4.0, 5.0), (3.0, -7.0)], trials=4, seed=5, repeats=2)
    assert {(s.task, s.horizon, s.search) for s in specs} == {("three-finger", 2, "branch_and_bound")}
    serial = [r.metrics for r in run_specs(specs)]
    assert [r.metrics for r in run_specs(specs, workers=2)] == serial
    assert serial == [run_trial(s).metrics for s in specs]
    assert len({m["steps"] for m in serial}) > 1 and all(10.0 <= m["motor_min"] for m in serial)
    # a store of a user config resumes (here in the pool) after an interruption
    path = tmp_path / "trials.jsonl"

    def stop(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_specs(specs, store=TrialStore(path, specs), progress=stop)
    store = TrialStore(path, specs)
    assert 0 < len(store.done) < len(specs)
    assert [r.metrics for r in run_specs(specs, workers=2, store=store)] == serial
    assert len(TrialStore(path, specs).done) == len(specs)
    # ... and is told apart from the same trials on another config
    other = config_trials(cfg.replace(weights=pg.CostWeights(1.0, 0.1, 20.0, 5.0, 0.0)), [(6.0, 2.0), (-4.0, 5.0), (3.0, -7.0)],
                          trials=4, seed=5, repeats=2)
    with pytest.raises(pg.ConfigError, match="different run"):
        TrialStore(path, other)


def test_existing_paper_stores_keep_their_settings_signature(specs):
    import hashlib

    from postgrasp import __version__

    # the signature a store of the paper's protocol had before specs carried configs (and before the source)
    h = hashlib.sha256(__version__.encode())
    for s in specs:
        h.update(repr((s.task, s.horizon, s.target, s.seed, s.key, s.group, s.search)).encode())
    assert settings_signature(specs) == h.hexdigest()[:16]
    assert signature(specs) != settings_signature(specs) and signature(specs, "0" * 16) != signature(specs)


def test_a_store_of_the_same_settings_from_other_code_starts_over(tmp_path, specs):
    path = tmp_path / "trials.jsonl"
    # a store written before stores recorded the source: its signature is the settings' signature
    path.write_text(json.dumps({"postgrasp_trials": 1, "signature": settings_signature(specs), "total": len(specs)})
                    + "\n" + json.dumps({"i": 0, "m": {"steps": 3}}) + "\n")
    store = TrialStore(path, specs)
    assert store.done == {} and "from other code (source unrecorded, now " in store.restarted
    head = json.loads(path.read_text().splitlines()[0])
    assert head["source"] == source_hash() and head["settings"] == settings_signature(specs)
    assert len(path.read_text().splitlines()) == 1  # the old trials are gone
    # the same store read back by the same code resumes
    store.add([(0, {"steps": 4})])
    again = TrialStore(path, specs)
    assert again.restarted is None and again.done == {0: {"steps": 4}}
    # ... and a store written by other code of these settings starts over, naming both sources
    lines = path.read_text().splitlines()
    lines[0] = json.dumps(dict(head, signature=signature(specs, "feedfacefeedface"), source="feedfacefeedface"))
    path.write_text("\n".join(lines) + "\n")
    other = TrialStore(path, specs)
    assert other.done == {} and f"source feedfacefeedface, now {source_hash()}): starting over" in other.restarted


@pytest.mark.slow
def test_ray_runs_user_and_paper_configs_in_one_run(tmp_path, specs, serial):
    pytest.importorskip("ray")
    from postgrasp.io.config import loads_config
    from postgrasp.trials import config_trials

    mine = config_trials(loads_config(USER_CONFIG), [(6.0, 2.0), (-4.0, 5.0)], trials=3, seed=1)
    mixed = list(specs) + mine
    expected = serial + [run_trial(s).metrics for s in mine]
    assert [r.metrics for r in run_specs(mixed, workers=2, executor="ray")] == expected
