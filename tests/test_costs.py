import numpy as np
import pytest

import postgrasp as pg
from postgrasp.costs import build_terms, evaluate_sequence


def terms_of(cfg):
    return {t.name: t for t in build_terms(cfg)}


def test_motor_limit_margin_analytic():
    cfg = pg.paper_config("2d")
    t = terms_of(cfg)["motor_limit"]
    m = np.array([[1.5, 45, 45, 88.5, 45], [3.0, 45, 45, 87.0, 45]])
    out = t.stage(None, None, m, None, None)
    # (3 - 1.5)/3 = 0.5 -> 0.25 on each side, weight 50
    assert out.tolist() == pytest.approx([50 * 0.5, 0.0])


def test_grasp_margin_analytic():
    cfg = pg.paper_config("2d")
    t = terms_of(cfg)["grasp_margin"]
    m = np.array([[45, 45, 45, 39, 45], [45, 45, 45, 45, 50]])
    # ring 6 degrees below its 45 degree floor: (6/3)^2 = 4, weight 10
    assert t.stage(None, None, m, None, None).tolist() == pytest.approx([40.0, 0.0])


def test_switching_and_magnitude_analytic():
    cfg = pg.paper_config("2d")
    sw = terms_of(cfg)["switching"]
    mag = terms_of(cfg)["action_magnitude"]
    a = np.array([7, 7, 1])
    prev = np.array([-1, 8, 1])
    # |[1,-1] - [-1,1]|^2 = 8, weight 0.1; none before the first action; none for a repeat
    assert sw.stage(None, None, None, a, prev).tolist() == pytest.approx([0.0, 0.8, 0.0])
    assert mag.stage(None, None, None, a, prev).tolist() == pytest.approx([0.1, 0.1, 0.05])


def test_pose_error_with_q():
    cfg = pg.paper_config("2d").replace(task=pg.Task([0.0, 0.0], Q=[[2.0, 0.5], [0.5, 1.0]], threshold=1.5))
    t = terms_of(cfg)["pose_error"]
    e = np.array([1.0, -2.0])
    out = t.stage(np.zeros(2), -e[None, :], None, None, None)
    assert out[0] == pytest.approx(e @ np.array([[2.0, 0.5], [0.5, 1.0]]) @ e)


def test_evaluate_sequence_sums_terms():
    cfg = pg.paper_config("2d")
    ev = evaluate_sequence(cfg, build_terms(cfg), np.zeros(2), np.full(5, 45.0), np.array([10.0, 5.0]), (9, 9, 2), 1)
    assert ev.total == pytest.approx(sum(ev.terms.values()))
    assert ev.feasible
    # pose error: (10-1.3)^2+(5-.8)^2 + (10-2.6)^2+(5-1.6)^2 + (10-3.5)^2+(5-2.1)^2
    expect = 8.7**2 + 4.2**2 + 7.4**2 + 3.4**2 + 6.5**2 + 2.9**2
    assert ev.terms["pose_error"] == pytest.approx(expect)
    # switching: 1 -> 9: |[1,0,0]-[0,1,-1]|^2 = 3; 9 -> 9: 0; 9 -> 2: |[0,1,0]-[0,1,-1]|^2 = 1
    assert ev.terms["switching"] == pytest.approx(0.1 * 4)


def test_term_names_are_derived_from_the_term_classes():
    from postgrasp.costs import DEFAULT_TERMS, TERM_NAMES

    cfg = pg.paper_config("2d")
    assert TERM_NAMES == ("pose_error", "action_magnitude", "motor_limit", "grasp_margin", "switching")
    assert TERM_NAMES == tuple(c.name for c in DEFAULT_TERMS) == tuple(t.name for t in build_terms(cfg))


def test_each_term_is_the_sum_of_its_parts_and_the_stage_cost_of_all_terms():
    from postgrasp.costs import StageCost

    cfg = pg.paper_config("2d")
    terms = build_terms(cfg)
    rng = np.random.default_rng(0)
    N = 200
    motors = rng.uniform(-1, 91, (N, 5))  # limits and floors active in some rows
    pose, action, prev = rng.normal(0, 5, (N, 2)), rng.integers(0, 11, N), rng.integers(-1, 11, N)
    target = np.array([3.0, -2.0])
    per = [t.stage(target, pose, motors, action, prev) for t in terms]
    assert all((p >= 0).all() for p in per) and all(p.any() for p in per[:3] + per[4:])
    for t, p in zip(terms, per):
        parts = sum(q.stage(target, pose, motors, action, prev) for q in t.parts)
        np.testing.assert_allclose(p, parts, rtol=1e-12)
    np.testing.assert_allclose(StageCost(terms)(target, pose, motors, action, prev), sum(per), rtol=1e-12)


def test_evaluate_sequence_breaks_down_any_terms():
    from postgrasp.costs import ActionCost, CostTerm

    class Bias(CostTerm):
        name = "bias"

        def __init__(self):
            super().__init__(1.0)
            self.parts = (ActionCost(np.arange(11.0)),)

    cfg = pg.paper_config("2d")
    ev = evaluate_sequence(cfg, build_terms(cfg) + (Bias(),), np.zeros(2), np.full(5, 45.0), np.zeros(2), (9, 9, 2), 1)
    assert ev.terms["bias"] == 20.0 and ev.total == pytest.approx(sum(ev.terms.values()))


def test_motor_range_contains_is_the_one_feasibility_check():
    rng = pg.MotorRange(0.0, 90.0, np.full(5, 45.0))
    assert rng.contains([0.0, 90.0, 45.0]) and not rng.contains([0.0, 90.0 + 1e-12])
    np.testing.assert_array_equal(rng.contains(np.array([[0, 3], [-1e-12, 3], [6, 84]])), [True, False, True])
    assert rng.contains([3.0, 87.0], inset=3.0) and not rng.contains([2.9, 45.0], inset=3.0)
    assert rng.contains(np.zeros((4, 2, 5))).shape == (4, 2)
    # A sequence that ends exactly on a limit is feasible, one step beyond is not, everywhere.
    cfg = pg.paper_config("2d")
    m = np.array([87.0, 45, 45, 45, 45])
    assert evaluate_sequence(cfg, build_terms(cfg), np.zeros(2), m, np.zeros(2), (1,), None).feasible  # thumb +3
    assert not evaluate_sequence(cfg, build_terms(cfg), np.zeros(2), m, np.zeros(2), (1, 1), None).feasible
    plant = pg.TablePlant(cfg)
    plant.reset()
    plant.motors = m.copy()
    plant.apply(1)
    with pytest.raises(pg.PlantError, match="outside"):
        plant.apply(1)
