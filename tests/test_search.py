"""Exactness of every search method: equal to exhaustive search (and so to brute force)."""

import numpy as np
import pytest

import postgrasp as pg
from postgrasp.search import make_search
from postgrasp.search.base import Model
from postgrasp.search.dp import action_codes
from postgrasp.search.exhaustive import Exhaustive, LevelExhaustive
from postgrasp.search.hybrid import Hybrid
from postgrasp.search.registry import choose
from lanes import lane

METHODS = ("branch_and_bound", "dp", "depth_first", "hybrid")


def every_method(model):
    """Every registered method, plus the hybrid search handing over to depth-first at once and after a level."""
    return [make_search(model, name) for name in METHODS] + [Hybrid(model, switch_at=0), Hybrid(model, switch_at=3)]
N_STATES = 500


def random_states(cfg, n, rng):
    D, M, A = cfg.n_axes, cfg.actions.n_motors, cfg.actions.n_actions
    lo, hi = cfg.motors.lower, cfg.motors.upper
    span = hi - lo
    for i in range(n):
        pose = rng.uniform(-25, 25, D)
        target = pose + rng.normal(0, 6, D) if i % 4 else rng.uniform(-25, 25, D)
        kind = i % 3
        if kind == 0:
            motors = rng.uniform(lo, hi, M)
        elif kind == 1:  # near the limits
            near = rng.uniform(0, 0.08 * span, M)
            motors = np.where(rng.random(M) < 0.5, lo + near, hi - near)
        else:  # on the action-step grid, limits included
            motors = lo + rng.integers(0, int(span // cfg.actions.step) + 1, M) * cfg.actions.step
        previous = None if i % 2 == 0 else int(rng.integers(A))
        yield pose, motors, target, previous


def user_config(rng, opposites: bool, A: int = 7, M: int = 3, D: int = 2):
    if opposites:
        half = (A - 1) // 2
        sig = rng.integers(-1, 2, (half, M)).astype(float)
        sig[np.all(sig == 0, axis=1), 0] = 1.0
        mu = rng.normal(0, 1, (half, D)).round(2)
        sigma = np.vstack([np.zeros(M), sig, -sig])
        effects = np.vstack([np.zeros(D), mu, -mu])
    else:
        sigma = rng.integers(-2, 3, (A, M)).astype(float)
        effects = rng.normal(0.2, 1, (A, D)).round(2)
    return pg.Config(
        actions=pg.ActionSet(sigma, step=2.5),
        effects=pg.EffectTable(effects),
        motors=pg.MotorRange(-20.0, 40.0, np.full(M, 10.0), margin=2.5),
        weights=pg.CostWeights(pose=1.0, magnitude=0.2, limit=30.0, stability=5.0, switching=0.5),
        task=pg.Task(np.zeros(D), Q=np.diag(rng.uniform(0.5, 2.0, D))),
        grasp=pg.GraspFloor(support=(M - 1,), floor=[15.0]),
    )


def check_all_methods(cfg, H, states):
    model = Model(cfg, horizon=H)
    ref = Exhaustive(model)
    others = every_method(model)
    for pose, motors, target, previous in states:
        try:
            want = ref.solve(pose, motors, target, previous)
        except pg.InfeasibleError:
            for method in others:
                with pytest.raises(pg.InfeasibleError):
                    method.solve(pose, motors, target, previous)
            continue
        for method in others:
            got = method.solve(pose, motors, target, previous)
            assert got.sequence == want.sequence, (method.name, H, pose, motors, target, previous)
            assert got.cost == pytest.approx(want.cost, rel=1e-9, abs=1e-9)


#: (H, states): every case at N_STATES, but H = 4 and 5 at a push size (their full count is the ``full`` lane).
PAPER_CASES = [(1, N_STATES), (2, N_STATES), (3, N_STATES), *((4, n) for n in lane(200, N_STATES)),
               *((5, n) for n in lane(100, N_STATES))]
USER_CASES = [(1, N_STATES), (2, N_STATES), (3, N_STATES), (4, N_STATES), *((5, n) for n in lane(250, N_STATES))]


def _cases(cases):
    """``(H, n)`` pairs as parameters, the ``full`` mark of a lane's count kept."""
    out = []
    for H, n in cases:
        if isinstance(n, int):
            out.append(pytest.param(H, n, id=f"H{H}-n{n}"))
        else:
            out.append(pytest.param(H, n.values[0], id=f"H{H}-{n.id}", marks=n.marks))
    return out


@pytest.mark.parametrize("task", ["tilt", "2d"])
@pytest.mark.parametrize("H, n", _cases(PAPER_CASES))
def test_paper_problem_all_methods_equal_exhaustive(task, H, n):
    cfg = pg.paper_config(task)
    check_all_methods(cfg, H, random_states(cfg, n, np.random.default_rng(100 * H + len(task))))


@pytest.mark.parametrize("opposites", [True, False])
@pytest.mark.parametrize("H, n", _cases(USER_CASES))
def test_user_action_sets_all_methods_equal_exhaustive(opposites, H, n):
    rng = np.random.default_rng(7 * H + opposites)
    n_sets = 5
    for k in range(n_sets):
        cfg = user_config(rng, opposites)
        check_all_methods(cfg, H, random_states(cfg, n // n_sets, rng))


def test_exhaustive_precomputed_equals_level_enumeration():
    rng = np.random.default_rng(3)
    cfg = user_config(rng, opposites=False, A=5)
    model = Model(cfg, horizon=4)
    a, b = Exhaustive(model), LevelExhaustive(model)
    for st in random_states(cfg, 200, rng):
        try:
            x = a.solve(*st)
        except pg.InfeasibleError:
            with pytest.raises(pg.InfeasibleError):
                b.solve(*st)
            continue
        assert x.sequence == b.solve(*st).sequence


def episode_states(H, n):
    cfg = pg.paper_config("2d")
    planner, plant = pg.Planner(cfg), pg.TablePlant(cfg)
    out = []
    targets = [(10, 5), (15, -8), (-10, 8), (-15, -10), (20, 0), (3, 2)]
    i = 0
    while len(out) < n:
        tg = np.array(targets[i % len(targets)], dtype=float)
        ep = pg.run_episode(planner, plant, tg, seed=1000 * H + i)
        for k in range(ep.steps):
            out.append((ep.poses[k], ep.motors[k], tg, None if k == 0 else int(ep.actions[k - 1])))
        i += 1
    return out[:n]


@pytest.mark.slow
@pytest.mark.parametrize("H", [6, 7, 8])
def test_long_horizons_methods_agree_on_closed_loop_states(H):
    model = Model(pg.paper_config("2d"), horizon=H)
    bnb, dp = make_search(model, "branch_and_bound"), make_search(model, "dp")
    others = [make_search(model, "depth_first"), make_search(model, "hybrid"), Hybrid(model, switch_at=0)]
    for st in episode_states(H, 60):
        a, b = bnb.solve(*st), dp.solve(*st)
        assert a.sequence == b.sequence and a.cost == pytest.approx(b.cost, rel=1e-9)
        for method in others:
            c = method.solve(*st)
            assert c.sequence == b.sequence and c.cost == b.cost and c.optimal and c.gap == 0.0


def test_dp_codes_merge_exact_opposites():
    codes, classes = action_codes(Model(pg.paper_config("2d")))
    assert classes == 5  # five opposite pairs in Table 1
    assert codes[0] == 0
    assert all(codes[a] == -codes[b] for a, b in [(1, 4), (2, 5), (3, 6), (7, 8), (9, 10)])
    codes2, classes2 = action_codes(Model(user_config(np.random.default_rng(0), opposites=False)))
    assert classes2 >= 6


def test_auto_and_errors():
    cfg = pg.paper_config("2d")
    assert choose(Model(cfg, horizon=3)) is Exhaustive
    assert pg.Planner(cfg, horizon=8).search.name == "hybrid"
    with pytest.raises(pg.SearchError, match="exhaustive search at H = 7"):
        pg.Planner(cfg, search="exhaustive", horizon=7)
    with pytest.raises(pg.ConfigError) as err:
        pg.Planner(cfg, search="magic")
    assert err.value.field == "planner.search"


def test_dp_refuses_a_state_dependent_model():
    model = Model(pg.paper_config("2d"))
    model.constant_table = False
    with pytest.raises(pg.SearchError, match="constant effect table"):
        make_search(model, "dp")


def state_dependent_config(rng, H=3):
    base = pg.paper_config("2d", horizon=H)
    jac = rng.normal(0, 0.02, (11, 2, 5))
    jac[0] = 0.0
    eff = pg.EffectTable(base.effects.mu, jacobian=jac, reference=np.full(5, 45.0))
    return base.replace(effects=eff)


@pytest.mark.parametrize("H", [1, 2, 3])
def test_state_dependent_effects_are_planned_exactly(H):
    from brute import brute_plan

    rng = np.random.default_rng(50 + H)
    cfg = state_dependent_config(rng, H)
    model = Model(cfg)
    assert not model.constant_table
    searches = [make_search(model, "exhaustive"), make_search(model, "branch_and_bound"), make_search(model, "auto"),
                make_search(model, "depth_first"), Hybrid(model, switch_at=0), Hybrid(model, switch_at=3)]
    assert searches[0].name == "exhaustive" and isinstance(searches[0], LevelExhaustive)
    for st in random_states(cfg, 60 if H < 3 else 25, rng):
        ref = brute_plan(cfg, st[0].tolist(), st[1].tolist(), st[2].tolist(), st[3])
        for method in searches:
            if ref is None:
                with pytest.raises(pg.InfeasibleError):
                    method.solve(*st)
                continue
            got = method.solve(*st)
            assert got.sequence == ref[0], method.name
            assert got.cost == pytest.approx(ref[1], rel=1e-9, abs=1e-9)
    with pytest.raises(pg.SearchError, match="constant effect table"):
        make_search(model, "dp")


def test_state_dependent_plant_and_config_round_trip():
    from postgrasp.io import dump_config, loads_config

    cfg = state_dependent_config(np.random.default_rng(0))
    back = loads_config(dump_config(cfg))
    np.testing.assert_array_equal(back.effects.jacobian, cfg.effects.jacobian)
    plant = pg.TablePlant(cfg.replace(plant=pg.PlantSpec(effect_error=0.0, noise_sd=0.0)))
    plant.reset()
    plant.apply(9)
    obs = plant.apply(9)  # second step: the references moved, so the effect changed
    expect = cfg.effects.mu[9] * 2 + cfg.effects.jacobian[9] @ (np.array([45, 48, 42, 45, 45.0]) - 45.0)
    np.testing.assert_allclose(obs.pose, expect)
    ep = pg.run_episode(pg.Planner(cfg), pg.TablePlant(cfg), [10, 5], seed=0)
    assert ep.success


def test_frontier_limit_is_an_error_not_an_out_of_memory(monkeypatch):
    import postgrasp.search.frontier as fr

    monkeypatch.setattr(fr, "MAX_CHILDREN", 50)
    model = Model(pg.paper_config("2d"), horizon=6)
    bnb = make_search(model, "branch_and_bound")
    # a target right at the pose: thousands of near-optimal sequences, nothing to prune
    with pytest.raises(pg.SearchError, match="too many near-optimal sequences"):
        bnb.solve(np.zeros(2), np.full(5, 45.0), np.array([0.3, -0.2]), 1)


def margin_config(rng, H, K=1):
    base = pg.paper_config("2d", horizon=H)
    nu = rng.normal(0, 0.3, (11, K))
    nu[0] = 0.0
    nu[4], nu[5], nu[6], nu[8], nu[10] = -nu[1], -nu[2], -nu[3], -nu[7], -nu[9]  # keep exact opposites
    grasp = pg.GraspFloor(support=(3, 4), floor=[45.0, 45.0], margin_effect=nu, margin_min=np.full(K, 0.5),
                          margin_scale=np.full(K, 0.25))
    return base.replace(grasp=grasp)


@pytest.mark.parametrize("H", [1, 2, 3, 4])
@pytest.mark.parametrize("K", [1, 2])
def test_predictive_margin_all_methods_equal_brute_force(H, K):
    from brute import brute_plan

    rng = np.random.default_rng(10 * H + K)
    cfg = margin_config(rng, H, K)
    model = Model(cfg)
    methods = [make_search(model, "exhaustive")] + every_method(model)
    n = {1: 60, 2: 60, 3: 30, 4: 8}[H]
    for st in random_states(cfg, n, rng):
        g = rng.uniform(-0.5, 1.5, K)
        ref = brute_plan(cfg, st[0].tolist(), st[1].tolist(), st[2].tolist(), st[3], margin=g.tolist())
        for method in methods:
            if ref is None:
                with pytest.raises(pg.InfeasibleError):
                    method.solve(*st, g)
                continue
            got = method.solve(*st, g)
            assert got.sequence == ref[0], (method.name, g)
            assert got.cost == pytest.approx(ref[1], rel=1e-9, abs=1e-9)


def test_predictive_margin_in_the_planner_and_the_loop():
    cfg = margin_config(np.random.default_rng(1), 3)
    planner = pg.Planner(cfg)
    with pytest.raises(pg.ConfigError) as e:
        planner.plan([0, 0], [45] * 5, [10, 5])
    assert e.value.field == "margin"
    with pytest.raises(pg.ConfigError):
        pg.Planner(pg.paper_config("2d")).plan([0, 0], [45] * 5, [10, 5], margin=1.0)
    # a margin far below its minimum is expensive: the plan moves it up when it can
    nu = cfg.grasp.margin_effect[:, 0]
    low = planner.plan([0, 0], [45] * 5, [0.2, 0.1], None, margin=-2.0)
    assert nu[low.first] > 0 and low.terms["grasp_margin"] > 0
    # the table plant reports no margin: the loop says so
    with pytest.raises(pg.PlantError, match="reports no margin"):
        pg.run_episode(planner, pg.TablePlant(cfg), [10, 5], seed=0)
    # batch == single
    from postgrasp.io import dump_config, loads_config

    assert loads_config(dump_config(cfg)).grasp.margin_effect.tolist() == cfg.grasp.margin_effect.tolist()
    P = np.zeros((3, 2))
    plans = planner.plan_batch(P, np.full((3, 5), 45.0), [[5, 5], [1, 0], [-3, 2]], [None, 2, 9], [0.1, 1.0, -1.0])
    for b, (t, prev, g) in enumerate(zip([[5, 5], [1, 0], [-3, 2]], [None, 2, 9], [0.1, 1.0, -1.0])):
        assert plans[b].actions == planner.plan(P[b], [45.0] * 5, t, prev, margin=g).actions


# ----------------------------------------------------------------------------- toy cost terms
# Terms defined here alone, one of each kind the interface supports: every search must pick them
# up without edits and still equal a brute force (which evaluates them through the same term
# objects' generic stage, over its own independent enumeration and prediction).

from postgrasp.costs import (  # noqa: E402
    ActionCost, CostTerm, MarginPenalty, MotorPenalty, PairCost, PoseQuadratic, build_terms,
)


class ToyActionBias(CostTerm):
    """A per-action bias with a positive floor (so the branch-and-bound bound uses it)."""

    name = "toy_bias"

    def __init__(self, weight, n_actions):
        super().__init__(weight)
        self.parts = (ActionCost(weight * (0.5 + np.arange(n_actions) % 3)),)


class ToyPair(CostTerm):
    """A random (previous, action) cost, non-zero also with no previous action (row -1)."""

    name = "toy_pair"

    def __init__(self, weight, n_actions, rng):
        super().__init__(weight)
        self.parts = (PairCost(weight * rng.uniform(0.0, 1.0, (n_actions + 1, n_actions))),)


class ToyHoldMotor(CostTerm):
    """(m̂_j − c)² on one motor: quiet only at c, so nearly always active."""

    name = "toy_hold"

    def __init__(self, weight, motor, centre):
        super().__init__(weight)
        self.centre = centre
        self.parts = (MotorPenalty(weight, self.penalty, columns=[motor], quiet=(centre, centre)),)

    def penalty(self, x, k):
        return ((x - self.centre) / 10.0) ** 2


class ToyBand(CostTerm):
    """A band per motor on two motors, with per-column quiet intervals."""

    name = "toy_band"

    def __init__(self, weight, columns, lo, hi):
        super().__init__(weight)
        self.lo, self.hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        self.parts = (MotorPenalty(weight, self.penalty, columns=columns, quiet=(self.lo, self.hi)),)

    def penalty(self, x, k):
        return np.maximum(0.0, self.lo[k] - x) ** 2 + np.maximum(0.0, x - self.hi[k]) ** 2


class ToyMarginCeiling(CostTerm):
    """Predicted margins above a ceiling cost (a quiet interval bounded above)."""

    name = "toy_ceiling"

    def __init__(self, weight, ceiling):
        super().__init__(weight)
        self.ceiling = ceiling
        self.parts = (MarginPenalty(weight, self.penalty, quiet=(-np.inf, ceiling)),)

    def penalty(self, g, k):
        return np.maximum(0.0, g - self.ceiling) ** 2


class ToySecondPose(CostTerm):
    """A second pose quadratic with a semi-definite Q (its own bound, its own affine expansion)."""

    name = "toy_pose"

    def __init__(self, weight):
        super().__init__(weight)
        self.parts = (PoseQuadratic(weight, [[1.0, 0.0], [0.0, 0.0]]),)


class ToyGeneric(CostTerm):
    """No precomputable part: |error| on the first axis times a motor's distance from 45."""

    name = "toy_generic"

    def __init__(self, weight):
        super().__init__(weight)
        self.parts = None

    def stage(self, target, pose_next, motors_next, action, previous, margin_next=None):
        return self.weight * np.abs(target[0] - pose_next[:, 0]) * (1.0 + np.abs(motors_next[:, 1] - 45.0) / 45.0)


def toy_terms(cfg, rng, margin=False):
    A, M = cfg.actions.n_actions, cfg.actions.n_motors
    lo, hi = cfg.motors.lower, cfg.motors.upper
    mid = (lo + hi) / 2
    out = [ToyActionBias(0.2, A), ToyPair(0.3, A, rng), ToyHoldMotor(0.5, 1, mid),
           ToyBand(2.0, [0, M - 1], [lo + 10, mid - 5], [mid + 5, hi - 10]), ToySecondPose(0.4), ToyGeneric(0.5)]
    if margin:
        out.append(ToyMarginCeiling(3.0, 1.0))
    return out


def brute_with_terms(cfg, extra, pose, motors, target, previous, margin=None):
    """brute.py's cost plus the extra terms stage by stage, over its own enumeration; (sequence, cost) or None."""
    import itertools

    from brute import TIE_RTOL, sequence_cost

    H, A = cfg.horizon, cfg.actions.n_actions
    sigma, mu, step = cfg.actions.sigma.tolist(), cfg.effects.mu.tolist(), cfg.actions.step
    nu = cfg.grasp.margin_effect.tolist() if margin is not None else None
    costs = []
    for seq in itertools.product(range(A), repeat=H):
        J = sequence_cost(cfg, pose.tolist(), motors.tolist(), target.tolist(), seq, previous,
                          None if margin is None else margin.tolist())
        if J is None:
            continue
        s, csum, g = list(pose), [0.0] * len(motors), None if nu is None else list(margin)
        P, Mo, G = [], [], []
        for a in seq:
            s = [s[d] + mu[a][d] for d in range(len(s))]
            csum = [csum[j] + sigma[a][j] for j in range(len(csum))]
            P.append(s)
            Mo.append([motors[j] + step * csum[j] for j in range(len(csum))])
            if g is not None:
                g = [g[k] + nu[a][k] for k in range(len(g))]
                G.append(g)
        prev = [-1 if previous is None else previous] + list(seq[:-1])
        for t in extra:
            J += float(t.stage(target, np.array(P), np.array(Mo), np.array(seq), np.array(prev),
                               np.array(G) if G else None).sum())
        costs.append((J, seq))
    if not costs:
        return None
    best = min(J for J, _ in costs)
    return min(seq for J, seq in costs if J <= best + TIE_RTOL * max(1.0, abs(best))), best


def check_against_brute(cfg, extra, states, margins=None):
    model = Model(cfg, terms=build_terms(cfg) + tuple(extra))
    methods = [Exhaustive(model), LevelExhaustive(model)] + every_method(model)
    assert [p.name for p in model.terms][-len(extra):] == [t.name for t in extra]
    for i, st in enumerate(states):
        g = None if margins is None else margins[i]
        ref = brute_with_terms(cfg, extra, *st, margin=g)
        for method in methods:
            if ref is None:
                with pytest.raises(pg.InfeasibleError):
                    method.solve(*st, g)
                continue
            got = method.solve(*st, g)
            assert got.sequence == ref[0], (type(method).__name__, st, g)
            assert got.cost == pytest.approx(ref[1], rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("H", [1, 2, 3])
def test_toy_terms_paper_problem_every_method_equals_brute_force(H):
    rng = np.random.default_rng(300 + H)
    cfg = pg.paper_config("2d", horizon=H)
    check_against_brute(cfg, toy_terms(cfg, rng), list(random_states(cfg, {1: 40, 2: 30, 3: 12}[H], rng)))


@pytest.mark.parametrize("opposites", [True, False])
def test_toy_terms_user_action_sets_every_method_equals_brute_force(opposites):
    rng = np.random.default_rng(400 + opposites)
    for _ in range(3):
        cfg = user_config(rng, opposites, A=5).replace(horizon=4)
        check_against_brute(cfg, toy_terms(cfg, rng), list(random_states(cfg, 12, rng)))


@pytest.mark.parametrize("H", [1, 3])
def test_toy_terms_with_a_predictive_margin_every_method_equals_brute_force(H):
    rng = np.random.default_rng(500 + H)
    cfg = margin_config(rng, H, K=2)
    states = list(random_states(cfg, {1: 30, 3: 10}[H], rng))
    margins = [rng.uniform(-0.5, 2.5, 2) for _ in states]
    check_against_brute(cfg, toy_terms(cfg, rng, margin=True), states, margins)


def test_toy_terms_batch_equals_single_to_the_bit():
    rng = np.random.default_rng(6)
    cfg = margin_config(rng, 3, K=1)
    model = Model(cfg, terms=build_terms(cfg) + tuple(toy_terms(cfg, rng, margin=True)))
    ex = Exhaustive(model)
    states = list(random_states(cfg, 12, rng))
    g = [rng.uniform(-0.5, 2.5, 1) for _ in states]
    P, Mo, T = (np.array([s[i] for s in states]) for i in range(3))
    prev = [s[3] for s in states]
    batch = ex._cost_batch(P, Mo, T, prev, g)
    for b, st in enumerate(states):
        np.testing.assert_array_equal(batch[b], ex._cost_single(*st, g[b]))


def test_a_negative_term_is_refused():
    cfg = pg.paper_config("2d")
    with pytest.raises(pg.SearchError, match="non-negative"):
        Model(cfg, terms=build_terms(cfg) + (ToyActionBias(-1.0, cfg.actions.n_actions),))


def test_remaining_bound_is_admissible_and_uses_the_per_stage_floors():
    rng = np.random.default_rng(8)
    cfg = pg.paper_config("2d")
    extra = tuple(toy_terms(cfg, rng))
    for r in (1, 2, 3):
        model = Model(cfg, horizon=r, terms=build_terms(cfg) + extra)
        ref = LevelExhaustive(model)
        for pose, motors, target, previous in random_states(cfg, 30, rng):
            prev = 0 if previous is None else previous  # stages after a prefix always have a previous action
            try:
                best = ref.solve(pose, motors, target, prev).cost
            except pg.InfeasibleError:
                continue
            assert model.remaining_lower_bound(target, pose[None, :], r)[0] <= best + 1e-9
    # Tight where only the per-stage floor remains: at the target, the zero action costs exactly its bias.
    model = Model(cfg, terms=build_terms(cfg) + (ToyActionBias(1.0, cfg.actions.n_actions),))
    assert model.cost.floor == 0.5
    best = LevelExhaustive(model).solve(np.zeros(2), np.full(5, 45.0), np.zeros(2), 0)
    assert best.sequence == (0, 0, 0) and best.cost == pytest.approx(1.5)
    assert model.remaining_lower_bound(np.zeros(2), np.zeros((1, 2)), 3)[0] == pytest.approx(1.5)


# ----------------------------------------------------------------------------- anytime search and its bounds

import time  # noqa: E402

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as hst  # noqa: E402

from postgrasp.search.bounds import RemainingBound  # noqa: E402
from postgrasp.search.dfs import DepthFirst  # noqa: E402


def hard_states(n, rng, A=11):
    """Targets within a degree or a few of the pose: thousands of nearly tied sequences."""
    for i in range(n):
        pose = rng.uniform(-20, 20, 2)
        yield pose, rng.uniform(0, 90, 5), pose + rng.normal(0, [0.5, 3.0, 10.0][i % 3], 2), int(rng.integers(A))


@pytest.mark.parametrize("H", [6, 7])
def test_hard_states_every_long_horizon_method_agrees_to_the_bit(H):
    model = Model(pg.paper_config("2d"), horizon=H)
    dp = make_search(model, "dp")
    others = [make_search(model, "depth_first"), make_search(model, "hybrid"), Hybrid(model, switch_at=0)]
    for st in hard_states(12 if H == 6 else 6, np.random.default_rng(H)):
        want = dp.solve(*st)
        for method in others:
            got = method.solve(*st)
            assert (got.sequence, got.cost, got.optimal, got.gap) == (want.sequence, want.cost, True, 0.0), method.name


def test_warm_start_never_changes_the_answer():
    rng = np.random.default_rng(11)
    model = Model(pg.paper_config("2d"), horizon=5)
    ref = Exhaustive(model)
    methods = every_method(model)
    for st in hard_states(15, rng):
        want = ref.solve(*st)
        for warm in [want.sequence[1:], tuple(rng.integers(0, 11, 4)), want.sequence, (10,) * 9]:
            for method in methods:
                got = method.solve(*st, warm=warm)
                assert got.sequence == want.sequence and got.cost == pytest.approx(want.cost, rel=1e-9)


def test_rollout_follows_the_prefix_and_costs_like_the_searches():
    cfg = pg.paper_config("2d", horizon=4)
    model = Model(cfg)
    pose, motors, target = np.zeros(2), np.full(5, 45.0), np.array([3.0, -1.0])
    cost, seq = model.rollout(pose, motors, target, 2, prefix=(9, 9))
    assert seq[:2] == (9, 9) and len(seq) == 4
    assert cost == pytest.approx(pg.costs.evaluate_sequence(cfg, model.terms, pose, motors, target, seq, 2).total)
    assert model.rollout(pose, np.full(5, 89.0), target, 2, prefix=(1,) * 4)[0] == np.inf  # leaves the range


@pytest.mark.parametrize("extra", [False, True])
def test_remaining_bound_is_admissible(extra):
    rng = np.random.default_rng(20 + extra)
    cfg = pg.paper_config("2d")
    more = tuple(toy_terms(cfg, rng)) if extra else ()
    for r in (1, 2, 3):
        model = Model(cfg, horizon=r, terms=build_terms(cfg) + more)
        ref, bound = LevelExhaustive(model), RemainingBound(model)
        states = list(random_states(cfg, 40, rng)) + list(hard_states(20, rng))
        for pose, motors, target, previous in states:
            try:
                best = ref.solve(pose, motors, target, previous).cost
            except pg.InfeasibleError:
                continue
            last = np.array([model.previous_index(previous)])
            b = bound.at(target, motors)(pose[None, :], motors[None, :], last, r)[0]
            assert b <= best + 1e-9 * max(1.0, best), (r, pose, motors, target, previous)
            assert b >= model.remaining_lower_bound(target, pose[None, :], r)[0] - 1e-9 or previous is None


def test_remaining_bound_counts_the_floors_of_every_stage():
    cfg = pg.paper_config("2d")
    model = Model(cfg, horizon=4)
    bound = RemainingBound(model)
    # at the target with the grasp motors below their floor: every stage pays the floor penalty (no action moves them)
    motors = np.array([45.0, 45.0, 45.0, 30.0, 45.0])
    floor = 10.0 * ((45.0 - 30.0) / 3.0) ** 2
    b = bound.at(np.zeros(2), motors)(np.zeros((1, 2)), motors[None, :], np.array([0]), 4)[0]
    assert b == pytest.approx(4 * floor)
    assert LevelExhaustive(model).solve(np.zeros(2), motors, np.zeros(2), 0).cost == pytest.approx(4 * floor)
    # a target out of reach along the error direction: more than the pose-only bound
    t = np.array([12.0, 0.0])
    old = model.remaining_lower_bound(t, np.zeros((1, 2)), 4)[0]
    new = bound.at(t, np.full(5, 45.0))(np.zeros((1, 2)), np.full((1, 5), 45.0), np.array([0]), 4)[0]
    assert new > old


_MODELS: dict = {}


def deadline_setup(H):
    """One model, its exhaustive search and every method per horizon (built once for the property test)."""
    if H not in _MODELS:
        model = Model(pg.paper_config("2d"), horizon=H)
        _MODELS[H] = model, Exhaustive(model), {name: make_search(model, name) for name in METHODS}
    return _MODELS[H]


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=hst.integers(0, 10**6), budget_us=hst.floats(0.0, 3000.0), method=hst.sampled_from(METHODS),
       H=hst.integers(4, 5), switch=hst.integers(0, 64))
def test_a_deadline_returns_a_bounded_answer(seed, budget_us, method, H, switch):
    rng = np.random.default_rng(seed)
    model, exhaustive, searches = deadline_setup(H)
    search = searches[method] if method != "hybrid" else Hybrid(model, switch_at=switch, tight_above=switch)
    st = next(hard_states(1, rng)) if seed % 2 else next(random_states(model.cfg, 1, rng))
    try:
        want = exhaustive.solve(*st)
        best = want.cost
    except pg.InfeasibleError:
        with pytest.raises((pg.InfeasibleError, pg.DeadlineError)):
            search.solve(*st, deadline=time.perf_counter() + budget_us * 1e-6)
        return
    t0 = time.perf_counter()
    try:
        got = search.solve(*st, deadline=t0 + budget_us * 1e-6)
    except pg.DeadlineError:  # not even the greedy sequence in time
        assert time.perf_counter() - t0 > budget_us * 1e-6
        return
    tol = 1e-9 * max(1.0, best)
    assert got.cost >= best - tol
    assert got.cost - got.gap <= best + tol
    assert got.gap >= 0.0 and len(got.sequence) == H
    assert got.optimal == (got.gap == 0.0) or got.optimal is False
    if got.optimal:
        assert got.sequence == want.sequence


@pytest.mark.parametrize("method", ["dp", "branch_and_bound", "depth_first", "hybrid"])
def test_a_deadline_after_the_greedy_sequence_still_answers_flagged(method, monkeypatch):
    model = Model(pg.paper_config("2d"), horizon=8)
    search = make_search(model, method)
    st = (np.zeros(2), np.full(5, 45.0), np.array([0.3, -0.2]), 1)
    with pytest.raises(pg.DeadlineError, match="before any feasible"):  # not even the greedy sequence in time
        search.solve(*st, deadline=time.perf_counter() - 1.0)
    incumbent = model.incumbent
    # as if the deadline passed just after the greedy sequence was found
    monkeypatch.setattr(model, "incumbent", lambda *a, **k: incumbent(*a[:6]))
    got = search.solve(*st, deadline=time.perf_counter() - 1.0)
    want = make_search(model, "dp").solve(*st)
    assert not got.optimal and got.gap > 0 and got.cost >= want.cost and got.cost - got.gap <= want.cost + 1e-9


def test_no_feasible_sequence_by_the_deadline_is_a_deadline_error(monkeypatch):
    model = Model(pg.paper_config("2d"), horizon=8)
    monkeypatch.setattr(model, "incumbent", lambda *a, **k: (float("inf"), ()))  # as if no rollout were feasible
    for method in ("dp", "depth_first", "hybrid"):
        with pytest.raises(pg.DeadlineError, match="deadline"):
            make_search(model, method).solve(np.zeros(2), np.full(5, 45.0), np.array([0.3, -0.2]), 1,
                                             deadline=time.perf_counter() - 1.0)


def test_depth_first_memory_is_bounded_where_the_frontier_explodes(monkeypatch):
    import postgrasp.search.frontier as fr

    model = Model(pg.paper_config("2d"), horizon=6)
    st = (np.zeros(2), np.full(5, 45.0), np.array([0.3, -0.2]), 1)
    want = make_search(model, "dp").solve(*st)
    monkeypatch.setattr(fr, "MAX_CHILDREN", 50)
    with pytest.raises(pg.SearchError, match="too many near-optimal sequences"):
        make_search(model, "dp").solve(*st)
    got = DepthFirst(model).solve(*st)
    assert got.optimal and (got.sequence, got.cost) == (want.sequence, want.cost)
