"""The paper's bars for `postgrasp reproduce --repeats 20` (issue 2), checked on the library."""

import pytest

from postgrasp.experiments import PAPER_SWITCHES, PAPER_TABLE2, PAPER_TABLE3, aggregate, paper_protocol, run_trials

# sd of one 20-trial run of each metric (issue 2)
SD = {"final_error": 0.08, "average_error": 0.07, "steps": 0.14, "action_energy": 0.28, "switches": 0.11}
COLS = ("final_error", "average_error", "steps", "action_energy")


@pytest.mark.slow
def test_twenty_repeats_match_the_paper_within_three_sd():
    res = run_trials(paper_protocol(repeats=20, seed=0))
    doc = aggregate(res, 20, 0)
    assert doc["all_trials_succeeded"]
    lo, hi = doc["motor_range_seen"]
    assert 0 <= lo and hi <= 90
    for rows, paper in ((doc["single_axis"], PAPER_TABLE2), (doc["two_dim"], PAPER_TABLE3)):
        for row in rows:
            ref = paper[tuple(row["target"])]
            for i, col in enumerate(COLS):
                assert abs(row[col]["mean"] - ref[i]) <= 3 * SD[col], (row["target"], col, row[col], ref[i])
            assert row["success_rate"]["mean"] == 1.0
    for row in doc["horizon_comparison"]:
        assert abs(row["switches"]["mean"] - PAPER_SWITCHES[row["horizon"]]) <= 3 * SD["switches"]
