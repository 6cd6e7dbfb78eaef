import numpy as np
import pytest

import postgrasp as pg


def test_episode_reaches_target_and_respects_limits():
    cfg = pg.paper_config("2d")
    ep = pg.run_episode(pg.Planner(cfg), pg.TablePlant(cfg), [15, -8], seed=1)
    assert ep.success and ep.reason == "success"
    assert ep.errors[-1] < 1.5 and np.all(ep.errors[:-1] >= 1.5)
    assert ep.poses.shape == (ep.steps + 1, 2) and ep.motors.shape == (ep.steps + 1, 5)
    assert ep.terms.shape == (ep.steps, 5) and ep.latencies.shape == (ep.steps,)
    assert ep.motors.min() >= 0 and ep.motors.max() <= 90
    np.testing.assert_allclose(np.diff(ep.motors, axis=0), cfg.actions.increments[ep.actions])


def test_episode_stops_at_max_steps():
    cfg = pg.paper_config("tilt")
    ep = pg.run_episode(pg.Planner(cfg), pg.TablePlant(cfg), [200.0], seed=0, max_steps=5)
    assert not ep.success and ep.reason == "max_steps" and ep.steps == 5


def test_start_inside_threshold_executes_nothing():
    cfg = pg.paper_config("tilt")
    ep = pg.run_episode(pg.Planner(cfg), pg.TablePlant(cfg), [0.5], seed=0)
    assert ep.success and ep.steps == 0
    m = pg.episode_metrics(ep)
    assert m.steps == 0 and m.switches == 0 and m.action_energy == 0 and m.average_error == 0.5


def test_seeded_episodes_are_bit_reproducible():
    cfg = pg.paper_config("2d")
    a = pg.run_episode(pg.Planner(cfg), pg.TablePlant(cfg), [-10, 8], seed=42)
    b = pg.run_episode(pg.Planner(cfg), pg.TablePlant(cfg), [-10, 8], seed=42)
    assert a.poses.tobytes() == b.poses.tobytes() and a.actions.tolist() == b.actions.tolist()


def test_lockstep_batch_equals_single_episodes():
    cfg = pg.paper_config("2d")
    planner = pg.Planner(cfg)
    targets = [[10, 5], [15, -8], [-10, 8], [0.2, 0.1]]
    batch = pg.run_episodes(planner, [pg.TablePlant(cfg) for _ in targets], targets, seeds=[1, 2, 3, 4])
    for t, seed, ep in zip(targets, [1, 2, 3, 4], batch):
        one = pg.run_episode(planner, pg.TablePlant(cfg), t, seed=seed)
        assert one.poses.tobytes() == ep.poses.tobytes()
        assert one.actions.tolist() == ep.actions.tolist()
        assert one.costs.tobytes() == ep.costs.tobytes()


def test_online_updating_learns_the_executed_actions_true_effects():
    from postgrasp.calibration import OnlineEffectTable

    cfg = pg.paper_config("2d").replace(plant=pg.PlantSpec(effect_error=0.0, noise_sd=0.02))
    true = cfg.effects.mu * 1.5  # the plant moves 50 % more than the planner's table says
    online = OnlineEffectTable(cfg.effects.mu, window=5, min_samples=2)
    fixed = pg.run_episode(pg.Planner(cfg), pg.TablePlant(cfg, effects=true), [15, -8], seed=3)
    ep = pg.run_episode(pg.Planner(cfg), pg.TablePlant(cfg, effects=true), [15, -8], seed=3, online=online)
    assert ep.success
    used = np.flatnonzero(online.counts() >= 2)
    assert used.size >= 1
    np.testing.assert_allclose(online.mu[used], true[used], atol=0.06)
    # learning the larger effects, the planner needs no more steps than with its wrong table
    assert ep.steps <= fixed.steps
    with pytest.raises(ValueError, match="one episode"):
        pg.run_episodes(pg.Planner(cfg), [pg.TablePlant(cfg), pg.TablePlant(cfg)], [[1, 1], [2, 2]], online=online)


def test_a_plant_error_ends_the_episode_when_asked_and_raises_otherwise():
    import pytest

    from postgrasp.errors import PlantError

    cfg = pg.paper_config("2d")

    class Slips(pg.TablePlant):
        def apply(self, action):
            if self.steps == 3:
                raise PlantError("grasp lost (test)")
            return super().apply(action)

    ep = pg.run_episode(pg.Planner(cfg), Slips(cfg), [10, 5], seed=0, stop_on_plant_error=True)
    assert ep.reason == "error" and not ep.success and ep.steps == 3
    assert ep.poses.shape == (4, 2) and ep.actions.shape == (3,)
    with pytest.raises(PlantError):
        pg.run_episode(pg.Planner(cfg), Slips(cfg), [10, 5], seed=0)
