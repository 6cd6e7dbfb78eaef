"""The paper's bars for `postgrasp reproduce --repeats 20` (issue 2), checked on the library.

The published numbers are copied here from the paper (Tables 2 and 3, Section 3.2), not taken from
the package under test.
"""

import pytest

from postgrasp.experiments import aggregate, paper_protocol, run_trials

#: Table 2: target -> (final error, average error, steps, action energy).
PAPER_TABLE2 = {
    (10.0,): (0.50, 5.24, 7.35, 14.60),
    (15.0,): (0.43, 7.69, 11.25, 22.30),
    (20.0,): (0.63, 10.03, 15.40, 30.80),
    (-10.0,): (0.48, 5.23, 7.45, 14.80),
    (-15.0,): (0.44, 7.71, 11.30, 22.60),
    (-20.0,): (0.57, 9.97, 15.45, 30.90),
}
#: Table 3: target -> (final error, average error, steps, action energy).
PAPER_TABLE3 = {
    (10.0, 5.0): (1.05, 5.94, 7.15, 14.15),
    (15.0, -8.0): (0.99, 8.68, 12.95, 25.80),
    (-10.0, 8.0): (1.16, 6.61, 8.65, 17.10),
    (-15.0, -10.0): (0.96, 9.43, 11.30, 22.55),
    (20.0, 0.0): (0.94, 10.28, 16.25, 32.40),
}
#: Section 3.2: mean action switches in the 2-D task, H = 1 and H = 3.
PAPER_SWITCHES = {1: 3.70, 3: 3.13}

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
