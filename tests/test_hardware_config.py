"""The hand config: the example loads, every error names its field, the transmission is exact."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from servo_emulator import EXAMPLE, example_hand_dict, toml_dumps

from postgrasp.errors import ConfigError
from postgrasp.hardware.config import ServoSpec, hand_config_from_dict, load_hand_config, loads_hand_config


@pytest.fixture
def base():
    return example_hand_dict("/dev/ttyUSB9", 9870)


def test_example_loads():
    hand = load_hand_config(EXAMPLE)
    assert hand.motors.backend == "dynamixel" and [s.id for s in hand.servos] == [1, 2, 3, 4, 5]
    assert [s.name for s in hand.servos] == list(hand.planner.actions.motors)
    assert hand.refs_to_ticks([0, 0, 45, 90, 90]) == [1024, 3072, 1536, 2048, 2048]
    np.testing.assert_allclose(hand.ticks_to_refs([1536, 2560, 1536, 1536, 1536]), 45.0)
    assert hand.runtime.target == (15.0, -8.0) and hand.safety.torque_on_exit == "hold"


def test_toml_round_trip(base):
    a = hand_config_from_dict(base)
    b = loads_hand_config(toml_dumps(base))
    assert a.servos == b.servos and a.safety == b.safety and a.pose_source == b.pose_source


def test_transmission_clamps_and_refuses_non_finite():
    s = ServoSpec("thumb", 1, -1, 3072, 0.087890625, 2024, 3096)
    assert s.deg_to_ticks(45) == 2560 and s.deg_to_ticks(-1e6) == 3096 and s.deg_to_ticks(1e6) == 2024
    assert s.ticks_to_deg(2560) == 45.0
    with pytest.raises(ValueError):
        s.deg_to_ticks(float("nan"))


def _err(data):
    with pytest.raises(ConfigError) as e:
        hand_config_from_dict(data)
    return e.value


@pytest.mark.parametrize(
    "change,field,words",
    [
        (lambda d: d["motors"].update(backend="canbus"), "motors.backend", "unknown value (known: dynamixel, plant)"),
        (lambda d: d["motors"].pop("backend"), "motors.backend", "is required"),
        (lambda d: d["motors"]["servo"][3].update(id=2), "motors.servo[3].id",
         "duplicate motor ID (also motors.servo[1].id)"),
        (lambda d: d["motors"]["servo"][3].update(id=300), "motors.servo[3].id", "must be <= 252"),
        (lambda d: d.pop("pose_source"), "pose_source", "is required"),
        (lambda d: d["pose_source"].update(kind="ros"), "pose_source.kind", "unknown value"),
        (lambda d: d["pose_source"].update(kind="plant"), "pose_source.kind", 'needs motors.backend = "plant"'),
        (lambda d: d["motors"]["servo"][0].update(max_ticks=5000), "motors.servo[0].max_ticks",
         "outside the servo's range 0..4095"),
        (lambda d: d["motors"]["servo"][0].update(min_ticks=-1), "motors.servo[0].min_ticks",
         "outside the servo's range"),
        (lambda d: d["motors"]["servo"][2].update(zero_ticks=1200), "planner.motors.upper",
         "outside its range [1000, 2072]"),
        (lambda d: d["motors"]["servo"][1].update(direction=2), "motors.servo[1].direction", "must be 1 or -1"),
        (lambda d: d["motors"]["servo"][1].update(name="toe"), "motors.servo[1].name", "is not a planner motor"),
        (lambda d: d["motors"]["servo"][1].update(name="thumb"), "motors.servo[1].name", "already has a servo"),
        (lambda d: d["motors"]["servo"].pop(), "motors.servo", "has no servo for motor(s) pinky"),
        (lambda d: d["motors"]["servo"][1].update(speed=3), "motors.servo[1].speed", "unknown key"),
        (lambda d: d["motors"].update(protocol=1.0), "motors.protocol", "only Protocol 2.0"),
        (lambda d: d["safety"].update(watchdog_ms=0), "safety.watchdog_ms", "must be > 0"),
        (lambda d: d["safety"].update(watchdog_ms=2.0), "safety.watchdog_ms", "must exceed runtime.poll_ms"),
        (lambda d: d["runtime"].update(wait="forever"), "runtime.wait", "unknown value"),
        (lambda d: d["runtime"].update(target=[1.0]), "runtime.target", "must have 2 entries"),
        (lambda d: d.update(extras={}), "extras", "unknown section"),
        (lambda d: d["planner"].update(file="x.toml"), "planner", "needs exactly one of preset, file or config"),
        (lambda d: d["planner"].update(preset="paper-3d"), "planner.preset", "must be one of"),
        (lambda d: d["planner"].update(horizon=0), "planner.horizon", "must be >= 1"),
    ],
)
def test_each_error_names_its_field(base, change, field, words):
    data = copy.deepcopy(base)
    change(data)
    e = _err(data)
    assert e.field == field and words in str(e), str(e)


def test_planner_from_a_file_and_inline(tmp_path, base):
    from postgrasp.io.config import config_to_dict, dump_config
    from postgrasp.presets import paper_config

    (tmp_path / "p.toml").write_text(dump_config(paper_config("tilt")))
    data = copy.deepcopy(base)
    data["planner"] = {"file": "p.toml"}
    data["runtime"]["target"] = [10.0]
    path = tmp_path / "hand.toml"
    path.write_text(toml_dumps(data))
    assert load_hand_config(path).planner.n_axes == 1
    data["planner"] = {"config": config_to_dict(paper_config("tilt")), "horizon": 1}
    hand = hand_config_from_dict(data)
    assert hand.planner.n_axes == 1 and hand.planner.horizon == 1
    data["planner"]["config"]["weights"]["pose"] = -1.0
    assert _err(data).field == "planner.config.weights.pose"
    data["planner"] = {"file": "missing.toml"}
    path.write_text(toml_dumps(data))
    with pytest.raises(ConfigError, match="planner.file: config"):
        load_hand_config(path)


def test_missing_keys_take_the_spec_defaults():
    """Every default of a hand config is its spec dataclass's field default (written once)."""
    from postgrasp.hardware.config import MotorsSpec, PoseSourceSpec, RuntimeSpec, SafetySpec

    hand = hand_config_from_dict({"planner": {"preset": "paper-2d"}, "motors": {"backend": "plant"},
                                  "pose_source": {"kind": "plant"}})
    assert hand.motors == MotorsSpec(backend="plant")
    assert hand.pose_source == PoseSourceSpec(kind="plant")
    assert hand.safety == SafetySpec() and hand.runtime == RuntimeSpec() and hand.name == "hand"
    names = hand.planner.actions.motors
    servos = [{"name": n, "id": i + 1, "zero_ticks": 100} for i, n in enumerate(names)]
    hand = hand_config_from_dict({"planner": {"preset": "paper-2d"}, "motors": {"backend": "plant", "servo": servos},
                                  "pose_source": {"kind": "plant"}})
    assert hand.servos[0] == ServoSpec(names[0], 1, zero_ticks=100.0)


def test_known_keys_are_the_spec_fields(base):
    from dataclasses import fields

    from postgrasp.hardware.config import SafetySpec

    bad = copy.deepcopy(base)
    bad["safety"]["watchdog"] = 1
    with pytest.raises(ConfigError) as e:
        hand_config_from_dict(bad)
    assert e.value.field == "safety.watchdog"
    assert e.value.reason == f"unknown key (known: {', '.join(f.name for f in fields(SafetySpec))})"
    bad = copy.deepcopy(base)
    bad["motors"]["servos"] = []  # the field is servos, the key is servo
    with pytest.raises(ConfigError, match="unknown key .*latency_timer_ms, servo\\)"):
        hand_config_from_dict(bad)
