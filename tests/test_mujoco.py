"""The MuJoCo hand: grasp, determinism, flags, calibrated effects, closed loop, CLI."""

import subprocess
import sys

from dataclasses import replace

import numpy as np
import pytest

import postgrasp as pg

mujoco = pytest.importorskip("mujoco")

from postgrasp.calibration import calibrate  # noqa: E402
from postgrasp.cli import main  # noqa: E402
from postgrasp.plants import make_plant  # noqa: E402
from postgrasp.plants.mujoco import HandParams, build_mjcf  # noqa: E402
from postgrasp.plants.mujoco.plant import MujocoPlant  # noqa: E402


def mujoco_config(task="tilt", noise=0.0, **options):
    cfg = pg.paper_config(task)
    return cfg.replace(plant=pg.PlantSpec(kind="mujoco", effect_error=0.0, noise_sd=noise, options=options))


@pytest.fixture(scope="module")
def plant():
    p = make_plant(mujoco_config("2d"), seed=0)
    p.reset()
    return p


@pytest.fixture(scope="module")
def calibrated():
    cfg = mujoco_config("2d", noise=0.1)
    res = calibrate(MujocoPlant.from_config(cfg, seed=0), cfg, starts=6, walk=3, seed=0)
    return cfg, res


# ----------------------------------------------------------------------------- options


def test_unknown_or_bad_options_name_the_field():
    with pytest.raises(pg.ConfigError, match=r"plant\.options\.spool_radiuss"):
        MujocoPlant.from_config(mujoco_config(spool_radiuss=[0.01] * 5))
    with pytest.raises(pg.ConfigError, match=r"plant\.options\.coupling.*shape"):
        MujocoPlant.from_config(mujoco_config(coupling=[0.012, 0.006, 0.003]))
    with pytest.raises(pg.ConfigError, match=r"plant\.options\.object_mass.*> 0"):
        MujocoPlant.from_config(mujoco_config(object_mass=-1.0))
    with pytest.raises(pg.ConfigError, match=r"plant\.options\.cone"):
        MujocoPlant.from_config(mujoco_config(cone="round"))


def test_options_round_trip_and_the_mjcf_loads():
    p = HandParams.from_options({"object_mass": 0.05, "coupling": [[0.012, 0.006, 0.003]] * 5})
    assert p.object_mass == 0.05
    assert HandParams.from_options(p.as_options()) == p
    # through a config file: every parameter explicit in [plant.options]
    from postgrasp.io.config import dump_config, load_config, loads_config

    cfg = mujoco_config("2d", **p.as_options())
    assert HandParams.from_options(loads_config(dump_config(cfg)).plant.options) == p
    assert HandParams.from_options(load_config("examples/mujoco-2d.toml").plant.options) == HandParams()  # v3
    v2 = HandParams.from_options(load_config("examples/mujoco-v2-2d.toml").plant.options)
    assert v2 == replace(HandParams(), base_x=(0.0, -0.033, 0.0, 0.021, 0.038), settle_windows=1,
                         tendon_offset=(-0.0078, -0.005, -0.0078, -0.005, -0.005),
                         tendon_stiffness=(1200.0, 1000.0, 1200.0, 1000.0, 1000.0))
    m = mujoco.MjModel.from_xml_string(build_mjcf(p))
    assert m.ntendon == 5 and m.nu == 5
    # eq. (1): tendon length is A_i . q_i
    assert np.allclose(m.wrap_prm[: 3], [0.012, 0.006, 0.003])


# ----------------------------------------------------------------------------- grasp


def test_grasp_flags_at_the_reference_grasp(plant):
    obs = plant.reset(seed=1)
    info = obs.info
    assert info["fingers_in_contact"] == 5 and info["in_contact"].all()
    assert not info["palm_contact"]
    assert np.all(info["normal_force"] > 0.05) and np.all(info["tension"] > 0.5)  # v3's pinky: 0.085 N
    assert info["margin"] > 1.0  # friction capacity is more than twice the weight
    assert obs.pose.shape == (2,) and info["angles"].shape == (3,)
    np.testing.assert_allclose(info["angles"], 0.0, atol=1e-9)  # the reference pose
    assert info["displacement"] < 1e-6


def test_grasp_holds_at_constant_references(plant):
    plant.reset()
    obs = plant.hold(2.0)
    assert np.max(np.abs(obs.info["angles"])) < 0.02
    assert obs.info["displacement"] < 0.05  # mm


def test_payload_can_rise_25_percent(plant):
    plant.reset()
    for a in (1, 1, 7):  # away from the reference grasp too
        plant.apply(a)
    before = plant.observe().info["angles"]
    plant.set_payload(1.25)
    try:
        settled = plant.hold(1.0).info["angles"]  # the heavier object sags a little, then holds
        obs = plant.hold(2.0)
    finally:
        plant.set_payload(1.0)
    assert obs.info["fingers_in_contact"] == 5 and not obs.info["palm_contact"]
    assert np.max(np.abs(settled - before)) < 1.5  # a static sag of the compliant grasp
    assert np.max(np.abs(obs.info["angles"] - settled)) < 0.05
    assert obs.info["margin"] > 0.25


def test_deterministic_and_save_restore_is_exact(plant):
    plant.reset()
    s = plant.save_state()
    a = [plant.apply(x).info["angles"] for x in (1, 2, 9)]
    plant.restore_state(s)
    b = [plant.apply(x).info["angles"] for x in (1, 2, 9)]
    np.testing.assert_array_equal(np.array(a), np.array(b))
    other = MujocoPlant.from_config(mujoco_config("2d"), seed=5)
    other.reset()
    c = [other.apply(x).info["angles"] for x in (1, 2, 9)]
    np.testing.assert_array_equal(np.array(a), np.array(c))


def test_observation_noise_is_the_option(plant):
    cfg = mujoco_config("tilt", noise=0.1)
    p = MujocoPlant.from_config(cfg, seed=3)
    seen = np.array([p.reset().pose[0] for _ in range(200)])
    assert abs(seen.std() - 0.1) < 0.02 and abs(seen.mean()) < 0.03
    obs = p.reset(seed=3)
    assert obs.pose.shape == (1,)
    np.testing.assert_allclose(obs.pose, obs.info["angles_observed"][:1])


def test_refuses_bad_actions(plant):
    plant.reset()
    with pytest.raises(pg.PlantError, match="action index"):
        plant.apply(11)
    with pytest.raises(pg.PlantError, match="outside"):
        for _ in range(20):
            plant.apply(9)  # index +3, middle -3: little effect on the pose


def test_relaxing_the_thumb_lowers_the_margin(plant):
    obs = plant.reset()
    margins = [obs.info["margin"]]
    for _ in range(15):  # thumb 45 -> 0 deg
        obs = plant.apply(4)
        margins.append(obs.info["margin"])
    # monotone down to thumb 9 deg; at 6-3 deg the box rolls over to a steeper tilt (a snap of the
    # thumb-middle pair, docs/mujoco.md) and the margin can rise once
    assert np.all(np.diff(margins[:13]) < 0)
    assert margins[-1] < margins[0] - 2.0
    assert obs.info["in_contact"][0] and obs.info["fingers_in_contact"] >= 2  # the prestretched thumb tendon still holds


def test_a_too_heavy_object_slips_out(plant):
    obs = plant.reset()
    assert obs.info["margin"] > 2.0
    plant.set_payload(15.0)  # 15 x the weight: more than the friction can carry (docs: holds 8-10 x)
    try:
        with pytest.raises(pg.PlantError, match="grasp lost|unstable"):
            plant.apply(0)
    finally:
        plant.set_payload(1.0)
    assert plant.reset().info["margin"] > 2.0  # reset restores the grasp and the payload


# ----------------------------------------------------------------------------- calibrated effects


def test_calibrated_effects_signs_and_magnitudes(calibrated):
    cfg, res = calibrated
    mu = res.mu
    assert res.kept.tolist() == [6] * 11
    assert abs(mu[0]).max() < 0.15  # the zero action
    # tilt: thumb and middle are an antagonistic pair (the thumb tilts the object one way, the curled
    # middle the other); the index tilts it like the middle, weakly; opposites are opposite
    assert 0.3 < mu[1, 0] < 1.5 and -1.5 < mu[4, 0] < -0.3
    assert -1.2 < mu[3, 0] < -0.25 and 0.25 < mu[6, 0] < 1.2
    assert -0.8 < mu[2, 0] < -0.05 and 0.1 < mu[5, 0] < 1.0
    assert mu[7, 0] > mu[1, 0] and mu[8, 0] < mu[4, 0]  # thumb and index combine
    # index against middle: v3's middle (at x = +10 mm) tilts more than the index, so the pair tilts
    assert mu[9, 0] > 0.2 and mu[10, 0] < -0.1
    # in-plane rotation: the index turns the object, against the middle; the thumb little, the middle alone barely
    assert 0.05 < mu[2, 1] < 2.5 and -2.5 < mu[5, 1] < -0.15
    assert mu[10, 1] < -0.2 and mu[9, 1] - mu[10, 1] > 0.25  # index against middle turns it
    assert abs(mu[1, 1]) < 0.45 and abs(mu[4, 1]) < 0.45
    assert abs(mu[3, 1]) < 0.25 and abs(mu[6, 1]) < 0.25
    # grasp margin: the thumb carries it
    assert res.margin_effect[1] > 0.2 and res.margin_effect[4] < -0.2
    assert abs(res.margin_effect[2]) < 0.2
    # the margin effects as a closure floor for P_stab: only the thumb carries the margin
    sens = res.margin_sensitivity(cfg)
    assert sens[0] > 0.2 and np.all(np.abs(sens[1:]) < 0.1)
    floor = res.grasp_floor(cfg, minimum=res.margin_start[0] - 10 * sens[0])
    assert floor.support == (0,)
    np.testing.assert_allclose(floor.floor, [45.0 - 30.0], atol=1e-6)


def test_a_state_dependent_margin_model_from_the_calibration(calibrated):
    cfg, res = calibrated
    g = res.margin_model(cfg, minimum=1.0, scale=0.25, bandwidth=6.0)
    N, A = res.starts, cfg.actions.n_actions
    assert g.state_dependent and g.margin_anchors.shape == (N, cfg.actions.n_motors)
    np.testing.assert_array_equal(g.margin_anchors, res.start_motors)
    np.testing.assert_array_equal(g.margin_anchors[0], cfg.motors.initial)  # start 0 is the grasp
    assert g.margin_anchor_effect.shape == (N, A, 1)
    # every probe kept the grasp: the anchors hold exactly the observed changes, and their median is the table's
    np.testing.assert_array_equal(g.margin_anchor_effect, res.margin_samples)
    np.testing.assert_allclose(np.median(g.margin_anchor_effect[:, :, 0], axis=0), res.margin_effect)
    # at the grasp the model predicts mostly what was observed there
    near = g.margin_at(cfg.motors.initial)[:, 0]
    assert np.corrcoef(near, res.margin_samples[0, :, 0])[0, 1] > 0.9
    planner = pg.Planner(cfg.replace(grasp=g))
    plan = planner.plan([0.0, 0.0], cfg.motors.initial, [5.0, 0.0], margin=res.margin_start[0])
    assert plan.actions and np.isfinite(plan.cost)


# ----------------------------------------------------------------------------- closed loop


def test_closed_loop_tilt_converges_with_the_calibrated_table(calibrated):
    cfg2, res = calibrated
    cfg = mujoco_config("tilt", noise=0.1)
    cfg = cfg.replace(effects=pg.EffectTable(res.mu[:, :1], axes=("tilt",)))
    planner = pg.Planner(cfg)
    plant = MujocoPlant.from_config(cfg, seed=0)
    for target, seed in ((4.0, 1), (-4.0, 2)):
        ep = pg.run_episode(planner, plant, [target], seed=seed)
        assert ep.success, (target, ep.errors)
        assert ep.steps < 20


# ----------------------------------------------------------------------------- CLI


def test_cli_model_export(tmp_path, capsys):
    out = tmp_path / "hand.xml"
    assert main(["model", "export", str(out)]) == 0
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.nkey == 1 and m.nu == 5
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    assert d.ncon >= 5  # the keyframe is the settled grasp: the fingers touch the object
    assert main(["model", "export", str(tmp_path / "hand.txt")]) == 2


def test_cli_calibrate_mujoco_writes_a_config(tmp_path):
    out = tmp_path / "t.toml"
    assert main(["calibrate", "--config", "examples/mujoco-v2-tilt.toml", "--starts", "2", "--walk", "2",
                 "--out", str(out), "--quiet"]) == 0
    cfg = pg.io.config.load_config(out) if hasattr(pg, "io") else None
    from postgrasp.io.config import load_config

    cfg = load_config(out)
    assert cfg.plant.kind == "mujoco" and cfg.effects.mu[1, 0] > 0.25


@pytest.mark.slow
def test_cli_render_writes_a_png(tmp_path):
    from extras import require_gl

    require_gl()  # one skip line naming the apt package when no GL back-end loads
    out = tmp_path / "g.png"
    r = subprocess.run([sys.executable, "-m", "postgrasp", "render", "--out", str(out), "--size", "120", "160",
                        "--actions", "a1"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    import matplotlib.image as mpimg

    img = mpimg.imread(str(out))
    assert img.shape[:2] == (120, 320) and img[..., :3].std() > 0.05  # two panels, not blank


def test_cli_reach(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["reach", "--config", "examples/mujoco-v2-tilt-calibrated.toml", "--target", "3", "--trials", "2",
                 "--out", str(out), "--quiet"]) == 0
    import json

    doc = json.loads(out.read_text())
    assert doc["summary"][0]["success_rate"] == 1.0
    assert doc["records"][0]["outcome"] == "success"
    png = tmp_path / "r.png"
    assert main(["reach", "--load", str(out), "--plot", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert "2/2 trials converged" in capsys.readouterr().out


def test_cli_simulate_on_the_hand_with_a_plot(tmp_path):
    png = tmp_path / "ep.png"
    assert main(["simulate", "--config", "examples/mujoco-v2-2d-calibrated.toml", "--target", "4", "8",
                 "--plot", str(png)]) == 0
    assert png.stat().st_size > 1000


def test_closed_loop_2d_converges_with_the_committed_calibrated_table():
    from postgrasp.io.config import load_config

    cfg = load_config("examples/mujoco-v2-2d-calibrated.toml")
    assert cfg.plant.kind == "mujoco" and cfg.plant.noise_sd == 0.1
    planner = pg.Planner(cfg)
    plant = make_plant(cfg, seed=0)
    for target, seed in (([-10.0, 8.0], 1), ([15.0, -8.0], 2), ([5.0, -8.0], 3)):  # two of Table 3's
        ep = pg.run_episode(planner, plant, target, seed=seed)
        assert ep.success and ep.steps < 30, (target, ep.errors)
        assert np.all(ep.motors >= 0) and np.all(ep.motors <= 90)


def test_committed_calibrated_table_matches_a_fresh_calibration(calibrated):
    from postgrasp.io.config import load_config

    committed = load_config("examples/mujoco-v2-2d-calibrated.toml").effects.mu
    _, res = calibrated  # 6 starts here, 20 for the committed one: same signs where the effect is clear
    clear = np.abs(committed) > 0.3
    assert np.all(np.sign(res.mu[clear]) == np.sign(committed[clear]))


def test_settle_windows_needs_consecutive_quiet_windows():
    with pytest.raises(pg.ConfigError, match=r"plant\.options\.settle_windows"):
        MujocoPlant.from_config(mujoco_config(settle_windows=0))
    assert HandParams().settle_windows == 3  # the default hand (v3); v1 and v2 configs pin 1
    times = {}
    for n in (1, 3):
        p = make_plant(mujoco_config("2d", settle_windows=n), seed=0)
        p.reset()
        times[n] = [p.apply(a).info["settle_time"] for a in (1, 1, 5, 3)]
    win = HandParams().settle_window
    assert all(t >= 3 * win - 1e-9 for t in times[3])
    assert all(t3 >= t1 - 1e-9 for t1, t3 in zip(times[1], times[3]))


def test_v3_candidate_reaches_the_targets_v2_misses():
    """examples/mujoco-2d-calibrated.toml (docs/mujoco.md, the reach study) converges on [20, 0] and [-15, -10]."""
    from postgrasp.io.config import load_config

    cfg = load_config("examples/mujoco-2d-calibrated.toml")
    assert cfg.plant.options["settle_windows"] == 3
    planner = pg.Planner(cfg)
    plant = make_plant(cfg, seed=0)
    for target, seed in (([-15.0, -10.0], 1), ([20.0, 0.0], 2)):
        ep = pg.run_episode(planner, plant, target, seed=seed)
        assert ep.success, (target, ep.errors)
        assert np.all(ep.motors >= 0) and np.all(ep.motors <= 90)


def test_cli_calibrate_per_finger_margin_minimums_and_a_state_model(tmp_path, capsys):
    from postgrasp.io.config import load_config

    out = tmp_path / "fingers.toml"
    base = ["calibrate", "--plant", "mujoco", "--preset", "paper-tilt", "--starts", "3", "--walk", "6", "--quiet",
            "--margin-key", "normal_force"]
    assert main([*base, "--margin-min", "0.6", "0.1", "0.4", "0.1", "-1", "--margin-bandwidth", "5",
                 "--spread", "20", "--out", str(out)]) == 0
    g = load_config(out).grasp
    assert g.margin_min.tolist() == [0.6, 0.1, 0.4, 0.1, -1.0] and g.margin_key == "normal_force"
    assert g.margin_anchors.shape == (3, 5) and g.margin_anchor_effect.shape == (3, 11, 5) and g.margin_bandwidth == 5.0
    capsys.readouterr()
    assert main([*base, "--margin-min", "0.6", "0.1", "0.4", "--out", str(tmp_path / "bad.toml")]) == 2
    err = capsys.readouterr().err
    assert "--margin-min" in err and "one per margin quantity" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "bad.toml").exists()


def test_margin_minimums_of_the_wrong_count_fail_before_any_probe():
    class Counting(MujocoPlant):  # the probes of a start state go through probe (batched) or apply
        applied = 0

        def apply(self, action):
            Counting.applied += 1
            return super().apply(action)

        def probe(self, state, actions):
            Counting.applied += len(actions)
            return super().probe(state, actions)

    cfg = mujoco_config("tilt")
    plant = Counting.from_config(cfg, seed=0)
    with pytest.raises(pg.ConfigError) as e:
        calibrate(plant, cfg, starts=3, walk=6, margin_key="normal_force", margin_min=[0.6, 0.1, 0.4])
    assert e.value.field == "margin_min" and "must be one number or 5" in e.value.reason
    with pytest.raises(pg.ConfigError) as e:
        calibrate(plant, cfg, starts=3, walk=6, margin_key="no_such_margin", margin_min=0.5)
    assert e.value.field == "margin_min" and "reports no grasp margin" in e.value.reason
    assert Counting.applied == 0
    res = calibrate(plant, cfg, starts=1, walk=0, margin_key="normal_force", margin_min=[0.6, 0.1, 0.4, 0.1, -1])
    assert Counting.applied > 0 and res.margin_effect.shape == (cfg.actions.n_actions, 5)


class OneByOne(MujocoPlant):
    """The same plant without the batch capabilities: calibrate walks, restores and applies one by one."""

    probe = property(lambda self: (_ for _ in ()).throw(AttributeError("probe")))
    walk_physics = property(lambda self: (_ for _ in ()).throw(AttributeError("walk_physics")))


def test_probing_on_threads_is_the_one_by_one_calibration_to_the_bit():
    cfg = mujoco_config("2d", noise=0.1)
    threaded = calibrate(MujocoPlant.from_config(cfg, seed=0), cfg, starts=3, walk=3, seed=0)
    serial = calibrate(OneByOne.from_config(cfg, seed=0), cfg, starts=3, walk=3, seed=0)
    for name in ("samples", "margin_samples", "mu", "margin_effect", "start_motors"):
        np.testing.assert_array_equal(getattr(threaded, name), getattr(serial, name), err_msg=name)
    # probe() itself: each action's observation as restore + apply gives it, and the plant left at the state
    p, q = MujocoPlant.from_config(cfg, seed=3), MujocoPlant.from_config(cfg, seed=3)
    p.reset(), q.reset()
    st = p.save_state()
    got = p.probe(st, [1, 4, 7, 0], threads=2)
    for a, obs in zip([1, 4, 7, 0], got):
        q.restore_state(st)  # the same hand, built twice: the snapshot is valid for both
        ref = q.apply(a)
        np.testing.assert_array_equal(obs.pose, ref.pose)
        assert obs.info["normal_force"].tolist() == ref.info["normal_force"].tolist()
    np.testing.assert_array_equal(p.save_state().physics, st.physics)
    with pytest.raises(pg.PlantError, match="action index"):
        p.probe(st, [11])


def test_simulate_writes_the_episode_up_to_a_lost_grasp(tmp_path, capsys):
    """A physics plant losing the object is an outcome of the run, not bad input: the episode is written."""
    import json

    out, png = tmp_path / "ep.json", tmp_path / "ep.png"
    rc = main(["simulate", "--config", "examples/mujoco-tilt-v3-250g.toml", "--target", "-15", "--seed", "4",
               "--out", str(out), "--plot", str(png)])
    assert rc == 1
    text = capsys.readouterr().out
    assert "FAILED (error: grasp lost after action" in text
    doc = json.loads(out.read_text())
    assert doc["stop"]["reason"] == "error" and doc["stop"]["message"].startswith("grasp lost")
    assert not doc["metrics"]["success"] and len(doc["actions"]) == len(doc["poses"]) - 1 >= 5
    assert png.stat().st_size > 0


@pytest.mark.slow
def test_walking_on_threads_is_the_one_by_one_calibration_even_where_walks_lose_the_grasp():
    failed = []

    class Counting(MujocoPlant):
        def replay(self, walk):
            try:
                return super().replay(walk)
            except pg.PlantError as exc:
                failed.append(str(exc))
                raise

    cfg = mujoco_config("tilt", noise=0.1, object_mass=0.25)
    fast = calibrate(Counting.from_config(cfg, seed=0), cfg, starts=10, walk=30, seed=0, spread=30.0)
    slow = calibrate(OneByOne.from_config(cfg, seed=0), cfg, starts=10, walk=30, seed=0, spread=30.0)
    assert failed and "grasp lost" in failed[0]  # a walk lost the object: the next walk replaced it
    for name in ("samples", "margin_samples", "start_motors", "kept", "probes", "timeouts"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), err_msg=name)
