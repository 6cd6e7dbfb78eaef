import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import postgrasp as pg
from brute import brute_plan
from lanes import lane

#: (H, states) per task; H = 4 at a push size (8 states), its full count of 30 in the ``full`` lane.
STATES = [pytest.param(1, 200, id="H1"), pytest.param(2, 200, id="H2"), pytest.param(3, 80, id="H3"),
          *(pytest.param(4, p.values[0], id=f"H4-{p.id}", marks=p.marks) for p in lane(8, 30))]


def random_states(cfg, n, rng):
    """Random states: anywhere, near the limits, on the limits; with and without a previous action."""
    D, M, A = cfg.n_axes, cfg.actions.n_motors, cfg.actions.n_actions
    for i in range(n):
        pose = rng.uniform(-25, 25, D)
        target = rng.uniform(-25, 25, D)
        kind = i % 3
        if kind == 0:
            motors = rng.uniform(0, 90, M)
        elif kind == 1:  # near the limits
            motors = np.where(rng.random(M) < 0.5, rng.uniform(0, 7, M), rng.uniform(83, 90, M))
        else:  # on the grid of the action step, limits included
            motors = rng.integers(0, 31, M) * 3.0
        previous = None if i % 2 == 0 else int(rng.integers(A))
        yield pose, motors, target, previous


@pytest.mark.parametrize("task", ["tilt", "2d"])
@pytest.mark.parametrize("H, n", STATES)
def test_exhaustive_equals_brute_force(task, H, n):
    cfg = pg.paper_config(task, horizon=H)
    planner = pg.Planner(cfg, search="exhaustive")
    rng = np.random.default_rng(1000 * H + len(task))
    for pose, motors, target, previous in random_states(cfg, n, rng):
        ref = brute_plan(cfg, pose.tolist(), motors.tolist(), target.tolist(), previous)
        plan = planner.plan(pose, motors, target, previous)
        assert plan.actions == ref[0], (pose, motors, target, previous)
        assert plan.cost == pytest.approx(ref[1], rel=1e-12, abs=1e-12)


def test_plan_api_and_breakdown():
    cfg = pg.paper_config("2d")
    plan = pg.Planner(cfg).plan([0.0, 0.0], [45.0] * 5, [10.0, 5.0])
    assert len(plan.actions) == 3 and plan.first == plan.actions[0]
    assert set(plan.terms) == set(pg.TERM_NAMES)
    assert plan.cost == pytest.approx(sum(plan.terms.values()))
    # the predicted trajectory is the table's prediction
    np.testing.assert_allclose(plan.poses[-1], sum(cfg.effects.mu[a] for a in plan.actions))
    np.testing.assert_allclose(plan.motors[-1], 45.0 + sum(cfg.actions.increments[a] for a in plan.actions))


def test_analytic_one_step_cost():
    # H = 1 from [0, 0] toward [10, 5]: J(a) = |s_d - mu_a|^2 + 0.05 |sigma_a|^2 (no limit, grasp or switch cost)
    cfg = pg.paper_config("2d", horizon=1)
    plan = pg.Planner(cfg).plan([0, 0], [45] * 5, [10, 5])
    mu, sig = cfg.effects.mu, cfg.actions.sigma
    J = ((np.array([10, 5]) - mu) ** 2).sum(1) + 0.05 * (sig**2).sum(1)
    assert plan.first == int(np.argmin(J)) == 9
    assert plan.cost == pytest.approx(J.min())


def test_ties_go_to_the_lexicographically_smallest_sequence():
    # At the target with a symmetric table, a0 a0 a0 costs 0 and wins; shifting by an opposite pair ties exactly
    cfg = pg.paper_config("tilt", horizon=2).replace(weights=pg.CostWeights(1, 0, 0, 0, 0))
    # target reachable by (a1, a4) or (a4, a1) or (a0, a0): all put s_2 = 0; pose error differs at h = 1 though
    plan = pg.Planner(cfg).plan([0.0], [45] * 5, [0.0])
    assert plan.actions == (0, 0)
    # Two actions with identical sigma and mu: the smaller index wins
    sig = np.array([[1.0], [1.0], [-1.0]])
    mu = np.array([[1.0], [1.0], [-1.0]])
    cfg2 = pg.Config(
        actions=pg.ActionSet(sig, step=1.0),
        effects=pg.EffectTable(mu),
        motors=pg.MotorRange(0, 10, [5.0], margin=1.0),
        weights=pg.CostWeights(),
        task=pg.Task([0.0]),
        horizon=2,
    )
    assert pg.Planner(cfg2).plan([0.0], [5.0], [2.0]).actions == (0, 0)


def test_infeasible_raises():
    sig = np.array([[1.0], [2.0]])
    cfg = pg.Config(
        actions=pg.ActionSet(sig, step=3.0),
        effects=pg.EffectTable(np.array([[1.0], [2.0]])),
        motors=pg.MotorRange(0, 10, [5.0], margin=1.0),
        weights=pg.CostWeights(),
        task=pg.Task([0.0]),
        horizon=2,
    )
    with pytest.raises(pg.InfeasibleError, match="no action sequence"):
        pg.Planner(cfg).plan([0.0], [5.0], [3.0])


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(pose=[0.0], motors=[45] * 5, target=[1.0, 2.0]), "pose"),
        (dict(pose=[0.0, 0.0], motors=[45] * 4, target=[1.0, 2.0]), "motors"),
        (dict(pose=[0.0, 0.0], motors=[45] * 5, target=[1.0]), "target"),
        (dict(pose=[0.0, np.nan], motors=[45] * 5, target=[1.0, 2.0]), "pose"),
        (dict(pose=[0.0, 0.0], motors=[45] * 5, target=[1.0, 2.0], previous=11), "previous"),
    ],
)
def test_plan_rejects_bad_input(kwargs, field):
    with pytest.raises(pg.ConfigError) as err:
        pg.Planner(pg.paper_config("2d")).plan(**kwargs)
    assert err.value.field == field


@st.composite
def action_problems(draw):
    A = draw(st.integers(1, 5))
    M = draw(st.integers(1, 3))
    D = draw(st.integers(1, 2))
    sigma = draw(st.lists(st.lists(st.integers(-2, 2), min_size=M, max_size=M), min_size=A, max_size=A))
    mu = draw(st.lists(st.lists(st.floats(-3, 3), min_size=D, max_size=D), min_size=A, max_size=A))
    step = draw(st.floats(0.5, 6.0))
    lo = draw(st.floats(-50, 50))
    width = draw(st.floats(5, 100))
    motors = draw(st.lists(st.floats(0, 1), min_size=M, max_size=M))
    H = draw(st.integers(1, 3))
    margin = draw(st.floats(0.1, 2.5))
    cfg = pg.Config(
        actions=pg.ActionSet(sigma, step=step),
        effects=pg.EffectTable(mu),
        motors=pg.MotorRange(lo, lo + width, [lo + f * width for f in motors], margin=margin),
        weights=pg.CostWeights(),
        task=pg.Task([0.0] * D),
        horizon=H,
    )
    pose = draw(st.lists(st.floats(-20, 20), min_size=D, max_size=D))
    target = draw(st.lists(st.floats(-20, 20), min_size=D, max_size=D))
    return cfg, pose, target


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(action_problems())
def test_no_planned_command_leaves_the_motor_range(problem):
    cfg, pose, target = problem
    planner = pg.Planner(cfg)
    motors = cfg.motors.initial
    lo, hi = cfg.motors.lower, cfg.motors.upper
    try:
        plan = planner.plan(pose, motors, target)
    except pg.InfeasibleError:
        assert brute_plan(cfg, pose, motors.tolist(), target, None) is None
        return
    assert np.all(plan.motors >= lo) and np.all(plan.motors <= hi)
    nxt = motors + cfg.actions.increments[plan.first]
    assert np.all(nxt >= lo) and np.all(nxt <= hi)
    ref = brute_plan(cfg, pose, motors.tolist(), target, None)
    assert plan.actions == ref[0]


def test_deadline_and_warm_start_in_the_planner(monkeypatch):
    cfg = pg.paper_config("2d", horizon=8)
    planner = pg.Planner(cfg)
    hard = ([0.0, 0.0], [45.0] * 5, [0.3, -0.2], 1)
    exact = planner.plan(*hard)
    assert exact.optimal and exact.gap == 0.0
    # finished in time: exactly the answer without a deadline, whatever the warm start
    for warm in (None, exact.actions[1:], (10,) * 8, ()):
        got = planner.plan(*hard, deadline_ms=10_000, warm=warm)
        assert (got.actions, got.cost, got.optimal, got.gap) == (exact.actions, exact.cost, True, 0.0)
    # a deadline too short for even the greedy sequence: DeadlineError
    with pytest.raises(pg.DeadlineError):
        planner.plan(*hard, deadline_ms=1e-6)
    # a deadline passing just after the greedy sequence: an answer anyway, flagged, bounded
    incumbent = planner.model.incumbent
    monkeypatch.setattr(planner.model, "incumbent", lambda *a, **k: incumbent(*a[:6]))
    late = planner.plan(*hard, deadline_ms=1e-6)
    assert not late.optimal and late.gap > 0 and len(late.actions) == 8
    assert late.cost >= exact.cost and late.cost - late.gap <= exact.cost + 1e-9
    assert late.cost == pytest.approx(sum(late.terms.values()))
    # the batch: one deadline for all; finished plans equal the single ones
    plans = planner.plan_batch([[0, 0], [1, 1]], [[45] * 5] * 2, [[0.3, -0.2], [10, 5]], [1, None],
                               deadline_ms=10_000, warm=[exact.actions[1:], None])
    assert plans[0].actions == exact.actions and plans[1].actions == planner.plan([1, 1], [45] * 5, [10, 5]).actions
    assert all(p.optimal for p in plans)
    assert not any(p.optimal for p in planner.plan_batch([[0, 0]] * 2, [[45] * 5] * 2, [[0.3, -0.2]] * 2, [1, 1],
                                                          deadline_ms=1e-6))


@pytest.mark.parametrize("bad", [0, -5, float("nan"), "20", True])
def test_a_bad_deadline_is_a_config_error(bad):
    with pytest.raises(pg.ConfigError) as err:
        pg.Planner(pg.paper_config("2d")).plan([0, 0], [45] * 5, [10, 5], deadline_ms=bad)
    assert err.value.field == "deadline_ms"


@pytest.mark.parametrize("bad", [[11], [0, -1], "ab", 3, [1.5]])
def test_a_bad_warm_start_is_a_config_error(bad):
    with pytest.raises(pg.ConfigError) as err:
        pg.Planner(pg.paper_config("2d")).plan([0, 0], [45] * 5, [10, 5], warm=bad)
    assert err.value.field == "warm"
