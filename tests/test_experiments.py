import numpy as np

from postgrasp.experiments import aggregate, paper_protocol, run_trial, run_trials


def test_protocol_layout():
    specs = paper_protocol(repeats=2, seed=3)
    assert len(specs) == 2 * (6 * 20 + 2 * 5 * 20)
    groups = {s.group for s in specs}
    assert groups == {"single_axis", "two_dim", "horizon_1"}
    assert len({(s.group, s.key) for s in specs}) == len(specs)
    # the H = 1 runs share their noise streams with the H = 3 runs (paired comparison)
    h1 = {s.key for s in specs if s.group == "horizon_1"}
    h3 = {s.key for s in specs if s.group == "two_dim"}
    assert h1 == h3


def test_results_do_not_depend_on_order():
    specs = paper_protocol(repeats=1, seed=11, trials=2)
    a = run_trials(specs)
    b = list(reversed(run_trials(list(reversed(specs)))))
    assert [r.metrics for r in a] == [r.metrics for r in b]
    doc_a = aggregate(a, 1, 11, trials=2)
    doc_b = aggregate(b[::-1], 1, 11, trials=2)
    assert doc_a == doc_b


def test_aggregate_means_and_sds():
    specs = paper_protocol(repeats=2, seed=0, trials=3)
    res = run_trials(specs)
    doc = aggregate(res, 2, 0, trials=3)
    assert doc["repeats"] == 2 and doc["trials"] == 3 and len(doc["single_axis"]) == 6 and len(doc["two_dim"]) == 5
    row = doc["single_axis"][0]
    per_rep = [
        np.mean([r.metrics["steps"] for r in res if r.spec.group == "single_axis" and r.spec.target == (10.0,)
                 and r.spec.repeat == k]) for k in (0, 1)
    ]
    assert row["steps"]["mean"] == np.mean(per_rep)
    assert row["steps"]["sd"] == np.std(per_rep, ddof=1)
    assert [h["horizon"] for h in doc["horizon_comparison"]] == [1, 3]
    assert set(doc["horizon_comparison"][0]) >= {"switches", "final_error", "average_error", "steps", "action_energy"}


def test_seed_changes_results():
    s1 = run_trial(paper_protocol(1, seed=1, trials=1)[0]).metrics
    s2 = run_trial(paper_protocol(1, seed=2, trials=1)[0]).metrics
    assert s1 != s2
