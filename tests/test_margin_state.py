"""The state-dependent grasp-margin model ([grasp] margin_anchors): validation, prediction, exact searches."""

from __future__ import annotations

import numpy as np
import pytest

import postgrasp as pg
from postgrasp.io import dump_config, loads_config

METHODS = ["exhaustive", "branch_and_bound", "dp", "depth_first", "hybrid", "auto"]


def state_config(rng, H, K=1, N=6):
    base = pg.paper_config("2d", horizon=H)
    nu = rng.normal(0, 0.3, (11, K))
    nu[0] = 0.0
    anchors = rng.uniform(30, 60, (N, 5))
    eff = nu[None] + rng.normal(0, 0.4, (N, 11, K))
    eff[:, 0] = 0.0
    grasp = pg.GraspFloor(support=(3, 4), floor=[45.0, 45.0], margin_effect=nu, margin_min=np.full(K, 0.5),
                          margin_scale=np.full(K, 0.25), margin_anchors=anchors, margin_anchor_effect=eff,
                          margin_bandwidth=6.0)
    return base.replace(grasp=grasp)


def test_margin_at_is_the_kernel_average_and_the_nearest_anchor_far_away():
    rng = np.random.default_rng(0)
    cfg = state_config(rng, 2, K=2)
    g = cfg.grasp
    a = g.margin_anchors
    # at an anchor far from the others, its own changes (the others' weights vanish)
    far = g.at(g.margin_effect)  # a constant model keeps margin_at = margin_effect
    assert far.margin_at([0.0] * 5) is far.margin_effect and not far.state_dependent
    w = np.exp(-0.5 * np.square(a - a[2]).sum(axis=1) / 36.0)
    assert np.allclose(g.margin_at(a[2]), np.tensordot(w / w.sum(), g.margin_anchor_effect, axes=1))
    nearest = int(np.argmin(np.square(a - 500.0).sum(axis=1)))
    assert np.allclose(g.margin_at([500.0] * 5), g.margin_anchor_effect[nearest])  # no extrapolation
    # K = 1: an (N, A) anchor effect is read as (N, A, 1)
    one = pg.GraspFloor(support=(3, 4), floor=[45.0, 45.0], margin_effect=np.zeros(11), margin_min=[0.5],
                        margin_anchors=[[45.0] * 5], margin_anchor_effect=[[0.1] * 11], margin_bandwidth=3.0)
    assert one.margin_anchor_effect.shape == (1, 11, 1) and one.margin_at([45.0] * 5).tolist() == [[0.1]] * 11


@pytest.mark.parametrize("H", [1, 2, 3])
@pytest.mark.parametrize("K", [1, 2])
def test_every_search_equals_brute_force_with_the_model_at_the_decision_state(H, K):
    from brute import brute_plan
    from test_search import random_states

    rng = np.random.default_rng(100 * H + K)
    cfg = state_config(rng, H, K)
    planners = {name: pg.Planner(cfg, search=name) for name in METHODS}
    n = {1: 40, 2: 25, 3: 8}[H]
    for st in random_states(cfg, n, rng):
        g = rng.uniform(-0.5, 1.5, K)
        ref = brute_plan(cfg, st[0].tolist(), st[1].tolist(), st[2].tolist(), st[3], margin=g.tolist())
        for name, planner in planners.items():
            if ref is None:
                with pytest.raises(pg.InfeasibleError):
                    planner.plan(*st, margin=g)
                continue
            got = planner.plan(*st, margin=g)
            assert got.actions == ref[0], (name, g)
            assert got.cost == pytest.approx(ref[1], rel=1e-9, abs=1e-9)
            assert sum(got.terms.values()) == pytest.approx(got.cost, rel=1e-9, abs=1e-9)


def test_the_model_depends_on_the_state_and_batch_equals_single():
    rng = np.random.default_rng(5)
    cfg = state_config(rng, 2)
    planner = pg.Planner(cfg)
    m1, m2 = cfg.grasp.margin_anchors[0], cfg.grasp.margin_anchors[1]
    assert not np.allclose(planner.at_state(m1).cfg.grasp.margin_effect, planner.at_state(m2).cfg.grasp.margin_effect)
    assert planner.at_state(m1).cfg.grasp.margin_effect.tolist() == cfg.grasp.margin_at(m1).tolist()
    P, Mo = np.zeros((3, 2)), np.stack([m1, m2, np.full(5, 45.0)])
    T, prev, G = [[5, 5], [1, 0], [-3, 2]], [None, 2, 9], [0.1, 1.0, -1.0]
    plans = planner.plan_batch(P, Mo, T, prev, G)
    for b in range(3):
        one = planner.plan(P[b], Mo[b], T[b], prev[b], margin=G[b])
        assert plans[b].actions == one.actions and plans[b].cost == one.cost
        assert plans[b].terms == one.terms
    # the rebound search (the exhaustive one recomputes its margin sums only) gives a new search's bits
    for method in METHODS:
        here = pg.Planner(cfg, search=method)
        fresh = pg.Planner(cfg.at_margin(cfg.grasp.margin_at(m2)), search=method)
        a, b = here.plan([1.0, -2.0], m2, [6.0, 3.0], 4, margin=0.7), fresh.plan([1.0, -2.0], m2, [6.0, 3.0], 4, margin=0.7)
        assert (a.actions, a.cost) == (b.actions, b.cost), method
    # a config without anchors plans as before (at_state is the planner itself)
    plain = pg.Planner(pg.paper_config("2d"))
    assert plain.at_state([45.0] * 5) is plain


def test_the_model_round_trips_through_toml():
    cfg = state_config(np.random.default_rng(1), 3, K=2)
    back = loads_config(dump_config(cfg))
    for name in ("margin_anchors", "margin_anchor_effect", "margin_effect"):
        assert getattr(back.grasp, name).tolist() == getattr(cfg.grasp, name).tolist()
    assert back.grasp.margin_bandwidth == cfg.grasp.margin_bandwidth


@pytest.mark.parametrize("change, field", [
    (dict(margin_anchors=[[45.0] * 4]), "grasp.margin_anchors"),
    (dict(margin_anchors=[[45.0, float("nan"), 45.0, 45.0, 45.0]]), "grasp.margin_anchors"),
    (dict(margin_anchor_effect=[[[0.0]] * 10]), "grasp.margin_anchor_effect"),
    (dict(margin_anchor_effect=None), "grasp.margin_anchor_effect"),
    (dict(margin_bandwidth=0.0), "grasp.margin_bandwidth"),
    (dict(margin_bandwidth=None), "grasp.margin_bandwidth"),
    (dict(margin_bandwidth="wide"), "grasp.margin_bandwidth"),
])
def test_bad_anchors_name_the_field(change, field):
    good = dict(support=(3, 4), floor=[45.0, 45.0], margin_effect=np.zeros(11), margin_min=[0.5],
                margin_anchors=[[45.0] * 5], margin_anchor_effect=[[[0.1]] * 11], margin_bandwidth=3.0)
    with pytest.raises(pg.ConfigError) as e:
        pg.paper_config("2d").replace(grasp=pg.GraspFloor(**{**good, **change}))
    assert e.value.field == field


def test_anchors_need_a_margin_model():
    with pytest.raises(pg.ConfigError) as e:
        pg.GraspFloor(support=(3, 4), floor=[45.0, 45.0], margin_bandwidth=3.0)
    assert e.value.field == "grasp.margin_bandwidth"
    with pytest.raises(pg.ConfigError) as e:
        pg.GraspFloor(support=(3, 4), floor=[45.0, 45.0], margin_anchors=[[45.0] * 5])
    assert e.value.field == "grasp.margin_anchors"
