"""The hand config: the example loads, every error names its field, the transmission is exact, every safety
knob has a maximum, hardware values are checked before any I/O; the emulator answers only at its baud rate."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from extras import require
from servo_emulator import EXAMPLE, example_hand_dict, toml_dumps
from servo_emulator import hang_guard  # noqa: F401 (autouse)

from postgrasp.errors import ConfigError
from postgrasp.hardware.config import (
    BAUD_RATES,
    SAFETY_BOUNDS,
    ServoSpec,
    hand_config_from_dict,
    load_hand_config,
    loads_hand_config,
)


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


# ----------------------------------------------------------------------------- bounds of the safety knobs


def _beyond(hi):
    return hi + 1 if isinstance(hi, int) else hi * 1.001


def _at_bound(name, value):
    """The example config with ``name`` (section.key) set to ``value`` (and what a legal config needs with it)."""
    data = example_hand_dict("/dev/ttyUSB9", 9870)
    section, key = name.split(".")
    data[section][key] = value
    if name == "runtime.poll_ms":
        data["safety"]["watchdog_ms"] = SAFETY_BOUNDS["safety.watchdog_ms"].hi  # the watchdog must exceed the poll
    return data


@pytest.mark.parametrize("name", sorted(SAFETY_BOUNDS))
def test_every_safety_knob_has_a_maximum(name):
    bound = SAFETY_BOUNDS[name]
    section, key = name.split(".")
    hand = hand_config_from_dict(_at_bound(name, bound.hi))  # at the bound: accepted
    assert getattr(getattr(hand, section), key) == bound.hi
    for value in (_beyond(bound.hi), 1e9 if isinstance(bound.hi, float) else 10**9):
        e = _err(_at_bound(name, value))
        assert e.field == name and f"must be <= {bound.hi:g} ({bound.why})" in str(e), str(e)


@pytest.mark.parametrize("rate", BAUD_RATES)
def test_the_servos_baud_rates_are_accepted(base, rate):
    base["motors"]["baudrate"] = rate
    assert hand_config_from_dict(base).motors.baudrate == rate


@pytest.mark.parametrize("rate, words", [
    (7, "is not a baud rate of the servos"),
    (4_000_000_000, "is not a baud rate of the servos"),
    (1_000_001, "is not a baud rate of the servos (one of 9,600, 57,600"),
    (4_500_000, "dynamixel-sdk cannot open a port at it"),
    (10_500_000, "dynamixel-sdk cannot open a port at it"),
    (0, "must be > 0"),
])
def test_other_baud_rates_are_refused(base, rate, words):
    base["motors"]["baudrate"] = rate
    e = _err(base)
    assert e.field == "motors.baudrate" and words in str(e), str(e)


@pytest.mark.parametrize("port", ["", "   "])
def test_an_empty_port_is_refused(base, port):
    base["motors"]["port"] = port
    e = _err(base)
    assert e.field == "motors.port" and "must name the serial port" in str(e)


def test_a_pose_host_must_resolve(base, capsys):
    base["pose_source"]["host"] = "no-such-host.invalid"
    e = _err(base)
    assert e.field == "pose_source.host" and "does not resolve" in str(e)
    base["pose_source"]["host"] = "localhost"
    assert hand_config_from_dict(base).pose_source.host == "localhost"
    assert capsys.readouterr().err == ""


def test_a_wildcard_pose_host_warns_on_stderr(base, capsys):
    base["pose_source"]["host"] = "0.0.0.0"
    assert hand_config_from_dict(base).pose_source.host == "0.0.0.0"
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pose_source.host = '0.0.0.0' binds the pose port on every network interface" in err[0]


@pytest.mark.parametrize("section, key, value", [
    ("safety", "watchdog_ms", 1e9),
    ("safety", "decision_deadline_ms", 1e9),
    ("safety", "settle_tolerance_deg", 1e9),
    ("pose_source", "max_jump_deg", 1e9),
    ("motors", "baudrate", 7),
    ("motors", "baudrate", 4_000_000_000),
    ("motors", "port", ""),
    ("pose_source", "host", "no-such-host.invalid"),
])
@pytest.mark.parametrize("command", [["hand", "check"], ["run"]])
def test_out_of_bounds_is_exit_2_before_any_io(tmp_path, capsys, section, key, value, command):
    """``postgrasp hand check|run --config bad.toml``: one line naming the field, exit 2, nothing on the bus or disk."""
    require("dynamixel")
    from servo_emulator import ServoEmulator

    from postgrasp.cli import main

    with ServoEmulator([1, 2, 3, 4, 5]) as emu:
        data = example_hand_dict(emu.port, 9870)
        data[section][key] = value
        path = tmp_path / "bad.toml"
        path.write_text(toml_dumps(data))
        log = tmp_path / "x.mcap"
        extra = ["--log", str(log)] if command == ["run"] else []
        assert main([*command, "--config", str(path), *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"error: {section}.{key} = " in err[0], err
        assert emu.counts["rx"] == 0 and emu.goal_log == [] and emu.torque_log == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


# ----------------------------------------------------------------------------- the emulator enforces the baud rate


def test_the_emulator_answers_only_at_its_baud_rate(tmp_path, capsys):
    """A client at another rate gets no answer (a real servo sees garbage): hand check fails, nothing moves."""
    require("dynamixel")
    from servo_emulator import ServoEmulator

    from postgrasp.cli import main

    with ServoEmulator([1, 2, 3, 4, 5], baudrate=57600) as emu:
        assert {s.baudrate for s in emu.servos.values()} == {57600} and emu.servos[1].get(8, 1) == 1  # Baud Rate (8)
        data = example_hand_dict(emu.port, 9870, motors={"baudrate": 1_000_000})
        path = tmp_path / "hand.toml"
        path.write_text(toml_dumps(data))
        assert main(["hand", "check", "--config", str(path)]) == 3
        assert "servos: pinging servo 'thumb' (id 1) failed" in capsys.readouterr().err
        assert emu.line_baudrate() == 1_000_000 and emu.counts["wrong_baud"] > 0 and emu.counts["tx"] == 0
        assert emu.goal_log == [] and emu.torque_log == []


def test_the_twin_refuses_a_hand_config_at_another_baud_rate(tmp_path):
    """`postgrasp twin` serves its servos at the hand config's rate: a config at another rate fails `hand check`."""
    require("dynamixel")
    import subprocess
    import sys

    from servo_emulator import TwinProcess, free_udp_port

    udp = free_udp_port()
    with TwinProcess(tmp_path, example_hand_dict("/dev/null", udp, motors={"baudrate": 57600})) as twin:
        wrong = {**twin.hand, "motors": {**twin.hand["motors"], "baudrate": 1_000_000}}
        path = tmp_path / "wrong.toml"
        path.write_text(toml_dumps(wrong))
        r = subprocess.run([sys.executable, "-m", "postgrasp", "hand", "check", "--config", str(path)],
                           capture_output=True, text=True, timeout=60, check=False)
        assert r.returncode == 3 and "servos: pinging servo 'thumb' (id 1) failed" in r.stderr, r.stdout + r.stderr
        r = subprocess.run([sys.executable, "-m", "postgrasp", "hand", "check", "--config", twin.hand_path],
                           capture_output=True, text=True, timeout=60, check=False)
        assert r.returncode == 0 and "postgrasp hand check: ok" in r.stdout, r.stdout + r.stderr


def test_the_docs_quote_every_bound():
    """docs/hardware.md's bounds table is SAFETY_BOUNDS (the one place), row for row."""
    import re
    from pathlib import Path

    text = (Path(EXAMPLE).parents[1] / "docs" / "hardware.md").read_text()
    rows = dict(re.findall(r"^\| `([a-z_]+\.[a-z_]+)` \| [0-9.]+ \| ([0-9.]+) \| .* \|$", text, flags=re.MULTILINE))
    assert rows == {name: f"{b.hi:g}" for name, b in SAFETY_BOUNDS.items()}
