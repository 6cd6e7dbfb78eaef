"""The one closed loop (postgrasp.loop): stop rules, policies, the learner hook, refusals and stops, records."""

from __future__ import annotations

import numpy as np
import pytest

from servo_emulator import example_hand_dict  # noqa: F401 (the example hand config)

import postgrasp as pg
from postgrasp.episode import Episode
from postgrasp.errors import InfeasibleError
from postgrasp.loop import (
    STOP_REASONS,
    EffectLearner,
    Loop,
    PlannerPolicy,
    PlantActuator,
    ScriptedPolicy,
    Step,
    Stop,
    StopRules,
)


def _step(k, error):
    return Step(k, np.zeros(2), np.zeros(5), error)


def _loop(cfg, policy, rules, seed=3, **kw):
    plant_side = PlantActuator([pg.TablePlant(cfg)], kw.pop("on_step", None))
    loop = Loop(policy, plant_side, rules, **kw)
    loop.begin([np.array([15.0, -8.0])], plant_side.start([seed]))
    return loop, plant_side


def _episode(loop, cfg, b=0):
    tr = loop.tracks[b]
    return Episode.from_steps(tr.steps, tr.target, tr.reason, loop.rules.threshold or 0.0, cfg.actions.sigma)


def _plant_hand(**runtime):
    from postgrasp.hardware.config import hand_config_from_dict

    data = example_hand_dict("/dev/null", 0)
    data["motors"] = {"backend": "plant"}
    data["pose_source"] = {"kind": "plant"}
    data["runtime"].update(runtime)
    return hand_config_from_dict(data)


# ----------------------------------------------------------------------------- stop rules, once


def test_stop_rules_success_first_then_the_step_limit():
    rules = StopRules(1.5, 3)
    assert rules.check(_step(0, 2.0)) is None and rules.check(_step(2, 1.5)) is None
    reason, message = rules.check(_step(3, 1.2))  # both hold: success wins
    assert reason == "success" and message == "pose error 1.200° < threshold 1.5° after 3 steps"
    reason, message = rules.check(_step(3, 4.0))
    assert reason == "max_steps" and message == "3 steps without reaching the threshold (error 4.000°)"
    assert StopRules(None, 3).check(_step(1, 0.0)) is None  # no success rule (a probing run)
    cfg = pg.paper_config("2d")
    assert StopRules.of(cfg) == StopRules(cfg.task.threshold, cfg.task.max_steps)
    assert StopRules.of(cfg, 0.5, 7) == StopRules(0.5, 7)


def test_every_stop_reason_has_one_definition():
    from postgrasp.hardware import runtime

    assert runtime.STOP_REASONS is STOP_REASONS
    assert set(runtime.EXIT_CODES) <= set(STOP_REASONS)
    assert runtime.StepRecord is Step


def test_simulation_and_runtime_stop_by_the_same_rules():
    """The same task, planner and seed: the runtime on the plant backend stops where simulation stops."""
    from postgrasp.hardware.runtime import Runtime, make_io

    hand = _plant_hand(seed=4, max_steps=6)
    backend, source, _ = make_io(hand)
    res = Runtime(hand, backend, source, target=[15.0, -8.0], signals=False).run()
    sim = pg.run_episode(pg.Planner(hand.planner), pg.TablePlant(hand.planner, seed=4), [15.0, -8.0], max_steps=6)
    assert res.reason == sim.reason and res.steps == sim.steps
    assert res.episode.actions.tolist() == sim.actions.tolist()
    np.testing.assert_array_equal(res.episode.poses, sim.poses)


def test_infeasible_stops_the_runtime_and_raises_in_simulation():
    class Nowhere:
        margin_key = None

        def decide(self, tracks):
            raise InfeasibleError("no sequence keeps the motors inside their range")

        def use_effects(self, mu):
            pass

    cfg = pg.paper_config("2d")
    loop, _ = _loop(cfg, Nowhere(), StopRules.of(cfg))
    with pytest.raises(InfeasibleError):
        loop.run()
    loop, _ = _loop(cfg, Nowhere(), StopRules.of(cfg, infeasible=True))
    loop.run()
    tr = loop.tracks[0]
    assert tr.reason == "infeasible" and "inside their range" in tr.message and len(tr.steps) == 1


# ----------------------------------------------------------------------------- the planner through the stepper


def test_the_lockstep_loop_is_run_episodes():
    cfg = pg.paper_config("2d")
    planner = pg.Planner(cfg)
    targets = [np.array(t, dtype=float) for t in ([10, 5], [15, -8], [-10, 8])]
    plant_side = PlantActuator([pg.TablePlant(cfg) for _ in targets])
    loop = Loop(PlannerPolicy(planner), plant_side, StopRules.of(cfg))
    loop.begin(targets, plant_side.start([1, 2, 3]))
    tracks = loop.run()
    for tr, ep in zip(tracks, pg.run_episodes(planner, [pg.TablePlant(cfg) for _ in targets], targets, [1, 2, 3])):
        mine = Episode.from_steps(tr.steps, tr.target, tr.reason, cfg.task.threshold, cfg.actions.sigma)
        assert mine.poses.tobytes() == ep.poses.tobytes() and mine.costs.tobytes() == ep.costs.tobytes()
        assert mine.terms.tobytes() == ep.terms.tobytes() and mine.actions.tolist() == ep.actions.tolist()
        assert [s.k for s in tr.steps] == list(range(ep.steps + 1))
        assert all(s.executed and s.plan is not None and s.plan.first == s.action for s in tr.steps[:-1])
        assert tr.steps[-1].action is None  # the step that stopped the episode decides nothing


def test_a_deadline_applies_to_every_track_of_a_lockstep_loop():
    """With several tracks and a deadline each track is planned on its own, with its own warm start."""
    cfg = pg.paper_config("2d")
    planner = pg.Planner(cfg)
    targets = [np.array(t, dtype=float) for t in ([10, 5], [15, -8], [-10, 8])]
    plant_side = PlantActuator([pg.TablePlant(cfg) for _ in targets])
    loop = Loop(PlannerPolicy(planner, deadline_ms=1e4), plant_side, StopRules.of(cfg))
    loop.begin(targets, plant_side.start([1, 2, 3]))
    tracks = loop.run()
    eps = pg.run_episodes(planner, [pg.TablePlant(cfg) for _ in targets], targets, [1, 2, 3])
    for tr, ep in zip(tracks, eps):  # a generous deadline: every plan optimal, the same episodes
        assert [s.action for s in tr.steps[:-1]] == ep.actions.tolist()
        assert all(s.plan.optimal for s in tr.steps[:-1])
    # a deadline already past: each track gets its own answer, the incumbent flagged as not optimal
    # (or (None, None) where not even a feasible sequence was found in time), never a DeadlineError
    late = PlannerPolicy(pg.Planner(cfg.replace(horizon=10)), deadline_ms=1e-9)
    plant_side = PlantActuator([pg.TablePlant(cfg) for _ in targets])
    loop = Loop(late, plant_side, StopRules.of(cfg))
    loop.begin(targets, plant_side.start([1, 2, 3]))
    decisions = late.decide(loop.tracks)
    assert len(decisions) == 3
    for action, plan in decisions:
        assert (action, plan) == (None, None) or (not plan.optimal and plan.first == action and plan.gap >= 0)


# ----------------------------------------------------------------------------- probing: chosen actions, same loop


def test_scripted_actions_run_through_the_same_loop():
    cfg = pg.paper_config("2d")
    probe = [1, 4, 2, 0, 5]
    seen = []
    loop, _ = _loop(cfg, ScriptedPolicy(probe), StopRules(None, 50), on_step=lambda b, k, plan, obs: seen.append(k))
    loop.run()
    tr = loop.tracks[0]
    assert tr.reason == "max_steps" and tr.message == "the 5 scripted actions are done"
    assert [s.action for s in tr.steps[:-1]] == probe and seen == [0, 1, 2, 3, 4]
    # the same as applying the actions by hand, to the bit
    plant = pg.TablePlant(cfg)
    obs = [plant.reset(seed=3)] + [plant.apply(a) for a in probe]
    assert np.array([s.pose for s in tr.steps]).tobytes() == np.array([o.pose for o in obs]).tobytes()
    ep = _episode(loop, cfg)
    np.testing.assert_array_equal(np.diff(ep.motors, axis=0), cfg.actions.increments[probe])
    assert np.isnan(ep.costs).all() and ep.terms.shape == (5, 5) and np.isnan(ep.terms).all()


def test_a_probe_on_the_runtime_goes_through_its_clamping():
    """Chosen actions on the hand take the same safety path as planned ones: clamped at the motor range."""
    from postgrasp.hardware.runtime import Runtime, make_io

    hand = _plant_hand(max_steps=50)
    backend, source, follower = make_io(hand)
    res = Runtime(hand, backend, source, target=[0.0, 0.0], signals=False, policy=ScriptedPolicy([1] * 18),
                  rules=StopRules(None, 50, infeasible=True)).run()
    assert res.reason == "max_steps" and "18 scripted actions" in res.message
    thumb = res.episode.motors[:, 0]
    assert thumb.max() == hand.planner.motors.upper and thumb[-1] == 90.0  # 45 + 15 x 3, then held
    assert follower.actions == [1] * 15  # the three clamped commands moved nothing
    clamped = [f for f in res.faults if f[1] == "clamped"]
    assert [f[0] for f in clamped] == [15, 16, 17]


def test_a_bad_probe_action_is_refused_before_anything_moves():
    from postgrasp.hardware.runtime import Runtime, make_io

    hand = _plant_hand()
    backend, source, follower = make_io(hand)
    res = Runtime(hand, backend, source, target=[5.0, 5.0], signals=False, policy=ScriptedPolicy([99])).run()
    assert res.reason == "error" and "action = 99" in res.message and res.exit_code == 3
    assert follower.actions == [] and res.steps == 0


# ----------------------------------------------------------------------------- the learner hook


class Recorder:
    def __init__(self):
        self.calls = []

    def learn(self, step, outcome, policy, target):
        self.calls.append((step.k, step.action, outcome.k, outcome.pose - step.pose))


def test_the_learner_sees_each_executed_step_with_its_outcome():
    cfg = pg.paper_config("2d")
    rec = Recorder()
    loop, _ = _loop(cfg, PlannerPolicy(pg.Planner(cfg)), StopRules.of(cfg), learner=rec)
    loop.run()
    steps = loop.tracks[0].steps
    assert [c[:3] for c in rec.calls] == [(s.k, s.action, s.k + 1) for s in steps[:-1]]
    for (_, _, _, change), s, t in zip(rec.calls, steps, steps[1:]):
        np.testing.assert_array_equal(change, t.pose - s.pose)


def test_the_effect_learner_is_run_episode_online_and_changes_the_table_between_decisions():
    from postgrasp.adapt import OnlineEffectTable

    cfg = pg.paper_config("2d").replace(plant=pg.PlantSpec(effect_error=0.0, noise_sd=0.02))
    true = cfg.effects.mu * 1.5
    ref = pg.run_episode(pg.Planner(cfg), pg.TablePlant(cfg, effects=true), [15, -8], seed=3,
                         online=OnlineEffectTable(cfg.effects.mu, window=5, min_samples=2))
    policy = PlannerPolicy(pg.Planner(cfg))
    tables = []

    class Watch(EffectLearner):
        def learn(self, step, outcome, policy, target):
            super().learn(step, outcome, policy, target)
            tables.append(policy.planner.cfg.effects.mu.copy())

    plant_side = PlantActuator([pg.TablePlant(cfg, effects=true)])
    loop = Loop(policy, plant_side, StopRules.of(cfg),
                learner=Watch(OnlineEffectTable(cfg.effects.mu, window=5, min_samples=2)))
    loop.begin([np.array([15.0, -8.0])], plant_side.start([3]))
    loop.run()
    ep = _episode(loop, cfg)
    assert ep.poses.tobytes() == ref.poses.tobytes() and ep.actions.tolist() == ref.actions.tolist()
    assert not np.array_equal(tables[-1], cfg.effects.mu)  # the planner planned with a learned table
    assert policy.planner.cfg.effects.mu.tobytes() == tables[-1].tobytes()


def test_the_runtime_feeds_its_learner():
    from postgrasp.hardware.runtime import Runtime, make_io

    hand = _plant_hand(seed=2)
    backend, source, _ = make_io(hand)
    rec = Recorder()
    res = Runtime(hand, backend, source, target=[10.0, 5.0], signals=False, learner=rec).run()
    assert res.success and [c[1] for c in rec.calls] == res.episode.actions.tolist()


# ----------------------------------------------------------------------------- refusals and stops from the plant side


class Picky(PlantActuator):
    """Refuses every first decision of a step, stops with a watchdog at ``stop_at``."""

    def __init__(self, plants, stop_at=None):
        super().__init__(plants)
        self.stop_at = stop_at
        self.refused: set[int] = set()
        self.recorded: list[tuple[int, int | None, bool]] = []

    def admit(self, b, step):
        if step.k in self.refused:
            return True
        self.refused.add(step.k)
        return False

    def execute(self, b, step):
        if step.k == self.stop_at:
            raise Stop("watchdog_pose", "no valid pose for 250 ms")
        return super().execute(b, step)

    def record(self, b, step):
        self.recorded.append((step.k, step.action, step.executed))


def test_a_refused_decision_is_recorded_then_decided_again_on_a_fresh_observation():
    cfg = pg.paper_config("2d")
    planner = pg.Planner(cfg)
    picky = Picky([pg.TablePlant(cfg)])
    loop = Loop(PlannerPolicy(planner), picky, StopRules.of(cfg))
    loop.begin([np.array([15.0, -8.0])], picky.start([3]))
    loop.run()
    ep = _episode(loop, cfg)
    ref = pg.run_episode(planner, pg.TablePlant(cfg), [15, -8], seed=3)
    assert ep.poses.tobytes() == ref.poses.tobytes() and ep.actions.tolist() == ref.actions.tolist()
    K = ep.steps
    # every step is recorded twice (refused, then executed) and the last once
    assert picky.recorded[:-1] == [r for k, a in enumerate(ep.actions.tolist()) for r in ((k, a, False), (k, a, True))]
    assert picky.recorded[-1] == (K, None, False)


def test_a_stop_from_the_plant_side_ends_the_episode_and_records_its_last_step_once():
    cfg = pg.paper_config("2d")
    picky = Picky([pg.TablePlant(cfg)], stop_at=2)
    picky.refused = set(range(100))  # admit everything
    loop = Loop(PlannerPolicy(pg.Planner(cfg)), picky, StopRules.of(cfg))
    loop.begin([np.array([15.0, -8.0])], picky.start([3]))
    assert loop.step() and loop.step() and loop.step()
    assert not loop.step() and not loop.running
    tr = loop.tracks[0]
    assert tr.reason == "watchdog_pose" and tr.message == "no valid pose for 250 ms"
    assert [r[0] for r in picky.recorded] == [0, 1, 2]  # step 2 (commanded, outcome unseen) once
    ep = _episode(loop, cfg)
    assert ep.steps == 2 and ep.reason == "watchdog_pose" and not ep.success
    loop.end(0, "interrupted", "late")  # an ended episode stays ended
    assert tr.reason == "watchdog_pose" and len(picky.recorded) == 3


# ----------------------------------------------------------------------------- one record: loop, log, episode


def test_the_log_reads_back_the_runtime_steps():
    pytest.importorskip("mcap")
    from postgrasp.hardware.runtime import Runtime, make_io
    from postgrasp.io.mcap import EpisodeLogger, log_episode, log_steps, read_log

    hand = _plant_hand(seed=5)
    backend, source, _ = make_io(hand)
    rt = Runtime(hand, backend, source, target=[-10.0, 8.0], signals=False)
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"
        rt.logger = EpisodeLogger(path, hand.planner, rt.target, source="run", max_steps=rt.max_steps)
        res = rt.run()
        log = read_log(path)
    back = log_steps(log)
    assert res.success and len(back) == len(res.records) == res.steps + 1
    for a, b in zip(res.records, back):
        assert (a.k, a.action, a.executed, a.clamped) == (b.k, b.action, b.executed, b.clamped)
        np.testing.assert_allclose(b.pose, a.pose, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(b.refs, a.refs)
        assert b.error == pytest.approx(a.error, abs=1e-12)
        if a.action is not None:
            assert b.cost == pytest.approx(a.cost) and b.terms == pytest.approx(a.terms)
            np.testing.assert_array_equal(b.command, a.command)
            assert b.latency == pytest.approx(a.latency) and set(b.timings) == set(a.timings)
    ep, _ = log_episode(log)
    np.testing.assert_allclose(ep.terms, res.episode.terms)
    np.testing.assert_allclose(ep.latencies, res.episode.latencies)
    assert ep.reason == res.reason == "success"


def test_the_old_log_module_still_imports_with_a_warning():
    pytest.importorskip("mcap")
    import importlib
    import sys

    sys.modules.pop("postgrasp.io.mcaplog", None)
    with pytest.warns(DeprecationWarning, match="postgrasp.io.mcap"):
        old = importlib.import_module("postgrasp.io.mcaplog")
    from postgrasp.errors import LogError
    from postgrasp.io import mcap

    assert old.LogError is mcap.LogError is LogError
    assert old.EpisodeLogger is mcap.EpisodeLogger and old.log_episode is mcap.log_episode
