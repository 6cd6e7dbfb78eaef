"""Result files as tables (#23 item 4): each loads with one pandas call, with its target, config digest and seed,
booleans as bool and numbers as float, and matches its JSON Schema in postgrasp/schemas (docs/results.md).

Every file here is written by the real command, run as a user runs it (a subprocess of ``python -m postgrasp``).
"""

import json
import math
import subprocess
import sys

import pytest

from postgrasp.io.results import SCHEMAS, schema
from postgrasp.trials import config_digest, paper_trial_config

pd = pytest.importorskip("pandas")
jsonschema = pytest.importorskip("jsonschema")


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "postgrasp", *args], capture_output=True, text=True, timeout=300,
                          cwd=cwd, check=False)


def validate(instance, name):
    validator = jsonschema.Draft202012Validator(schema(name))
    errors = [f"{list(e.absolute_path)}: {e.message}" for e in validator.iter_errors(instance)]
    assert not errors, errors[:5]


def records(df):
    """The rows as dicts of Python values, NaN as None (what a row's schema describes)."""
    return df.astype(object).where(df.notna(), None).to_dict("records")


def check_csv_rows(df, name):
    for row in records(df):
        validate(row, name)


@pytest.fixture(scope="module")
def reproduce(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    p = run("reproduce", "--trials", "2", "--repeats", "1", "--seed", "3", "--quiet", "--out", str(out))
    assert p.returncode == 0, p.stderr
    return out


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    out = tmp_path_factory.mktemp("simulate")
    p = run("simulate", "--preset", "paper-2d", "--target", "15", "-8", "--seed", "2", "--out", str(out / "ep.json"),
            "--log", str(out / "ep.mcap"))
    assert p.returncode == 0, p.stderr
    return out


def test_every_schema_is_shipped_and_valid():
    for name in set(SCHEMAS.values()):
        jsonschema.Draft202012Validator.check_schema(schema(name))


@pytest.mark.slow  # the module's reproduce run (about 5 s) is set up by the first of these
def test_reproduce_trials_csv_is_one_row_per_trial(reproduce):
    df = pd.read_csv(reproduce / "trials.csv")
    assert len(df) == (6 + 5 + 5) * 2  # Table 2's 6 targets, Table 3's 5 at H = 3 and at H = 1, 2 trials each
    assert df["success"].dtype == bool and df["success"].all()
    for col in ("final_error", "average_error", "action_energy", "motor_min", "target_tilt", "target_rotation"):
        assert df[col].dtype == float, col
    assert df["seed"].eq(3).all() and df["trial_index"].tolist() == list(range(len(df)))
    assert df["target_rotation"].isna().sum() == 12  # the tilt task has no rotation axis: NaN, not a string
    digests = {(t, h): config_digest(paper_trial_config(t, h)) for t, h in (("tilt", 3), ("2d", 3), ("2d", 1))}
    assert {(r.task, r.horizon): r.config_digest for r in df.itertuples()} == digests
    check_csv_rows(df, "trials.schema.json")
    # the table holds the numbers results.json aggregates (one repeat: the mean over the target's trials)
    doc = json.loads((reproduce / "results.json").read_text())
    validate(doc, "results.schema.json")
    tilt = df[df["group"] == "single_axis"].groupby("target_tilt")["final_error"].mean()
    for row in doc["single_axis"]:
        assert math.isclose(tilt[row["target"][0]], row["final_error"]["mean"], rel_tol=1e-12)
    two = df[df["group"] == "two_dim"].groupby(["target_tilt", "target_rotation"])["steps"].mean()
    assert [two[tuple(r["target"])] for r in doc["two_dim"]] == [r["steps"]["mean"] for r in doc["two_dim"]]


@pytest.mark.slow
def test_reproduce_results_csv_holds_the_tables_rows(reproduce):
    doc = json.loads((reproduce / "results.json").read_text())
    df = pd.read_csv(reproduce / "results.csv")
    assert df["table"].tolist() == ["single_axis"] * 6 + ["two_dim"] * 5 + ["horizon_comparison"] * 2
    assert df["final_error_mean"].dtype == float and df["target_rotation"].dtype == float
    assert df["final_error_mean"].tolist() == [r["final_error"]["mean"] for t in ("single_axis", "two_dim",
                                                                                    "horizon_comparison") for r in doc[t]]
    assert df["horizon"].tolist()[-2:] == [r["horizon"] for r in doc["horizon_comparison"]]
    assert df["outcomes_success"].sum() == doc["total_trials"] + 5 * 2  # the H = 3 2-D trials: Table 3 and comparison
    check_csv_rows(df, "results-rows.schema.json")


@pytest.mark.slow
def test_reproduce_trial_store_lines_match_their_schema(reproduce):
    lines = [json.loads(line) for line in (reproduce / "trials.jsonl").read_text().splitlines()]
    assert len(lines) == 1 + 32 and "source" in lines[0]
    for line in lines:
        validate(line, "trials-store.schema.json")
    table = pd.read_csv(reproduce / "trials.csv")
    steps = {line["i"]: line["m"]["steps"] for line in lines[1:]}
    assert [steps[i] for i in table["trial_index"]] == table["steps"].tolist()


@pytest.mark.slow
def test_study_horizon_trials_csv(tmp_path):
    out = tmp_path / "h"
    p = run("study", "horizon", "--horizons", "1", "--trials", "2", "--quiet", "--out", str(out))
    assert p.returncode == 0, p.stderr
    df = pd.read_csv(out / "trials.csv")
    assert len(df) == (6 + 5) * 2 and set(df["horizon"]) == {1}
    assert df["success"].dtype == bool and df["final_error"].dtype == float
    assert set(df["config_digest"]) == {config_digest(paper_trial_config(t, 1)) for t in ("tilt", "2d")}
    check_csv_rows(df, "trials.schema.json")
    assert "trials.csv" in p.stdout
    rows = pd.read_csv(out / "horizon_study.csv")
    assert rows["task"].tolist() == ["tilt", "2d"] and rows["latency_ms_p99"].dtype == float
    check_csv_rows(rows, "horizon-study-rows.schema.json")


@pytest.mark.slow
def test_study_baselines_tables(tmp_path):
    out = tmp_path / "b"
    p = run("study", "baselines", "--repeats", "1", "--trials", "1", "--quiet", "--out", str(out))
    assert p.returncode == 0, p.stderr
    trials = pd.read_csv(out / "trials.csv")
    assert len(trials) == 7 * 5 and trials["success"].dtype == bool  # 7 contenders, the paper's 5 2-D targets
    assert "planner" in set(trials["policy"]) and "random" in set(trials["policy"])
    check_csv_rows(trials, "trials.schema.json")
    rows = pd.read_csv(out / "baselines.csv")
    assert len(rows) == 7 * (1 + 5) and rows.loc[rows["scope"] == "overall", "target_tilt"].isna().all()
    check_csv_rows(rows, "baselines-rows.schema.json")


def test_study_adapt_tables(tmp_path):
    out = tmp_path / "a"
    p = run("study", "adapt", "--mismatches", "mirror", "--learners", "off", "oracle", "--trials", "1", "--quiet",
            "--out", str(out))
    assert p.returncode == 0, p.stderr
    trials = pd.read_csv(out / "trials.csv")
    assert set(trials["group"]) == {"mirror/off", "mirror/oracle"} and trials["success"].dtype == bool
    assert trials.groupby("group")["config_digest"].nunique().eq(1).all() and trials["config_digest"].nunique() == 2
    check_csv_rows(trials, "trials.schema.json")
    rows = pd.read_csv(out / "adapt_study.csv")
    doc = json.loads((out / "adapt_study.json").read_text())
    assert rows["learner"].tolist() == ["off", "oracle"] and rows["steps_mean"].tolist() == [
        r["steps"]["mean"] for r in doc["rows"]]
    check_csv_rows(rows, "adapt-rows.schema.json")


def test_calibrate_json_comes_with_a_table(tmp_path):
    js = tmp_path / "c.json"
    p = run("calibrate", "--preset", "paper-2d", "--starts", "2", "--json", str(js))
    assert p.returncode == 0, p.stderr
    doc = json.loads(js.read_text())
    df = pd.read_csv(tmp_path / "c.csv")
    assert df["action"].tolist() == doc["names"] and df["mu_rotation"].tolist() == [m[1] for m in doc["mu"]]
    assert df["kept"].tolist() == doc["kept"]
    check_csv_rows(df, "calibration-rows.schema.json")


def test_simulate_episode_json_and_its_steps_table(simulated):
    doc = json.loads((simulated / "ep.json").read_text())
    validate(doc, "episode.schema.json")
    df = pd.read_csv(simulated / "ep.csv")
    steps = doc["metrics"]["steps"]
    assert len(df) == steps + 1 and df["k"].tolist() == list(range(steps + 1))
    assert df["success"].dtype == bool and bool(df["success"].iloc[0]) == doc["metrics"]["success"]
    assert df["pose_tilt"].tolist() == [p[0] for p in doc["poses"]]  # exact: floats written as repr
    assert df["cost"].dtype == float and math.isnan(df["cost"].iloc[-1]) and df["cost"].iloc[:-1].tolist() == doc["costs"]
    assert df["plan"].iloc[0] == " ".join(doc["plans"][0]["sequence"])
    assert df["config_digest"].nunique() == 1 and df["seed"].eq(2).all()
    assert df["target_rotation"].eq(-8.0).all()
    check_csv_rows(df, "episode-steps.schema.json")


def test_log_export_csv_reads_as_booleans_and_floats(simulated, tmp_path):
    p = run("log", "export", str(simulated / "ep.mcap"), "--csv", str(tmp_path / "csv"))
    assert p.returncode == 0, p.stderr
    steps = pd.read_csv(tmp_path / "csv" / "steps.csv")
    n = json.loads((simulated / "ep.json").read_text())["metrics"]["steps"]
    assert len(steps) == n + 1
    assert steps["clamped"].dtype == bool and steps["executed"].dtype == bool
    assert steps["executed"].iloc[:-1].all() and not steps["executed"].iloc[-1]  # the last observation: no command
    for col in ("stamp", "error", "cost", "present_thumb", "current_thumb_ma", "plan_ms"):
        assert steps[col].dtype == float, col
    assert steps["present_thumb"].isna().all()  # a simulation has no servo feedback: NaN, not empty strings
    check_csv_rows(steps, "log-steps.schema.json")
    faults = pd.read_csv(tmp_path / "csv" / "faults.csv")
    assert list(faults.columns) == ["k", "kind", "message"] and len(faults) == 0


def test_reach_out_writes_a_trial_table(tmp_path):
    js = tmp_path / "r.json"
    p = run("reach", "--preset", "paper-2d", "--target", "4", "-1", "--target", "30", "30", "--trials", "2",
            "--seed", "5", "--quiet", "--out", str(js))
    assert p.returncode == 0, p.stderr
    df = pd.read_csv(tmp_path / "r.csv")
    doc = json.loads(js.read_text())
    assert len(df) == len(doc["records"]) == 4
    assert df["success"].dtype == bool and df["steps"].dtype == float and df["final_error"].dtype == float
    assert df["target_tilt"].tolist() == [4.0, 4.0, 30.0, 30.0] and df["seed"].eq(5).all()
    assert df["config_digest"].nunique() == 1
    check_csv_rows(df, "reach-trials.schema.json")


def test_an_unwritable_table_path_writes_nothing(tmp_path):
    (tmp_path / "ep.csv").mkdir()  # where the table of --out ep.json goes
    p = run("simulate", "--preset", "paper-2d", "--target", "15", "-8", "--out", str(tmp_path / "ep.json"))
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and "ep.csv" in p.stderr, p.stderr
    assert sorted(f.name for f in tmp_path.iterdir()) == ["ep.csv"] and not any((tmp_path / "ep.csv").iterdir())
