"""``postgrasp log export --ros2``: a ROS 2 bag that rosbags' ``AnyReader`` reads with its standard typestore.

Logs are real: ``postgrasp simulate --log`` in a subprocess, and a ``run`` of the real-time loop through
the real dynamixel-sdk on the servo emulator with packet loss (faults, present positions and currents).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from extras import needs, require

require("mcap")
require("ros2")

from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from postgrasp.cli import main  # noqa: E402
from postgrasp.errors import InputError, LogError  # noqa: E402
from postgrasp.io.mcap import read_log  # noqa: E402
from postgrasp.io.ros2 import ROS2_TOPICS, export_ros2  # noqa: E402

SIM_TOPICS = {t: k for t, k in ROS2_TOPICS.items() if t not in ("/joint_states", "/postgrasp/fault")}


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "postgrasp", *args], capture_output=True, text=True, timeout=120,
                          cwd=cwd)


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    p = cli("simulate", "--preset", "paper-2d", "--target", "10", "5", "--log", "ep.mcap", cwd=d)
    assert p.returncode == 0, p.stderr
    return d / "ep.mcap"


def read_bag(path):
    """{topic: [(bag time, message)]}, {topic: msgtype} read back by AnyReader with the Humble typestore."""
    out, kinds = {}, {}
    with AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
        for c in r.connections:
            kinds[c.topic] = c.msgtype
        for c, t, raw in r.messages():
            out.setdefault(c.topic, []).append((t, r.deserialize(raw, c.msgtype)))
    return out, kinds


def test_simulate_records_a_bag_directly_with_or_without_its_log(tmp_path):
    """``simulate --ros2 DIR``: the bag of the episode's log; without --log, no log is left behind."""
    p = cli("simulate", "--preset", "paper-2d", "--target", "10", "5", "--ros2", "bag", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert f"# wrote ROS 2 bag {Path('bag')} (mcap): " in p.stdout
    assert sorted(f.name for f in tmp_path.iterdir()) == ["bag"]  # no scratch log left
    direct, kinds = read_bag(tmp_path / "bag")
    assert kinds == SIM_TOPICS
    p = cli("simulate", "--preset", "paper-2d", "--target", "10", "5", "--ros2", "bag2", "--log", "ep.mcap",
            cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    with_log, _ = read_bag(tmp_path / "bag2")
    exported = cli("log", "export", "ep.mcap", "--ros2", "bag3", cwd=tmp_path)
    assert exported.returncode == 0, exported.stderr
    from_export, _ = read_bag(tmp_path / "bag3")
    assert {t: len(v) for t, v in with_log.items()} == {t: len(v) for t, v in from_export.items()} \
        == {t: len(v) for t, v in direct.items()}  # the same bag as log export writes, from the same episode
    for topic in ("/postgrasp/joint_reference", "/postgrasp/object_pose"):
        assert [t for t, _ in with_log[topic]] == [t for t, _ in from_export[topic]]
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    p = cli("simulate", "--preset", "paper-2d", "--target", "10", "5", "--ros2", "full", cwd=tmp_path)
    assert p.returncode == 2 and "--ros2" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert p.stdout == "" and sorted(f.name for f in (tmp_path / "full").iterdir()) == ["x"]

def _mcap_times(path, topic):
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        return [m.log_time for _s, _c, m in make_reader(fh).iter_messages(topics=[topic], log_time_order=False)]


def _stamp(header):
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def test_a_simulated_run_reads_back_with_anyreader(sim_log, tmp_path):
    p = cli("log", "export", str(sim_log), "--ros2", str(tmp_path / "bag"))
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith(f"wrote ROS 2 bag {tmp_path / 'bag'} (mcap): ") and "/tf" in p.stdout
    assert sorted(f.name for f in (tmp_path / "bag").iterdir()) == ["bag.mcap", "metadata.yaml"]
    log = read_log(sim_log)
    msgs, kinds = read_bag(tmp_path / "bag")
    assert kinds == SIM_TOPICS  # no servo data, no fault in a clean simulation
    n_obs = len(log.observations)
    counts = {t: len(v) for t, v in msgs.items()}
    assert counts == {"/postgrasp/joint_reference": n_obs, "/tf": n_obs, "/postgrasp/object_pose": n_obs,
                      "/postgrasp/joint_command": len(log.commands), "/postgrasp/plan": len(log.plans),
                      "/postgrasp/target_pose": 1, "/rosout": 1, "/postgrasp/stop": 1, "/postgrasp/meta": 1}
    assert n_obs == 8 and len(log.plans) == 7
    # Joint states: the planner's motors, the references in radians, stamped with the observation's stamp.
    for (t, js), o in zip(msgs["/postgrasp/joint_reference"], log.observations):
        assert js.name == log.meta["motors"] == ["thumb", "index", "middle", "ring", "pinky"]
        np.testing.assert_allclose(js.position, np.radians(o["refs"]), rtol=0, atol=1e-12)
        assert abs(_stamp(js.header) - o["stamp"]) < 1e-6 and len(js.effort) == 0
    np.testing.assert_allclose(msgs["/postgrasp/joint_command"][-1][1].position, np.radians(log.commands[-1]["refs"]))
    # Bag times are the MCAP log's message times, increasing.
    times = [t for t, _ in msgs["/postgrasp/joint_reference"]]
    assert times == _mcap_times(sim_log, "/postgrasp/observation") and all(np.diff(times) > 0)
    assert [t for t, _ in msgs["/postgrasp/plan"]] == _mcap_times(sim_log, "/postgrasp/plan")
    every = sorted(t for v in msgs.values() for t, _ in v)
    assert every[0] >= int(log.meta["started"] * 1e9) - 10**6
    # The records as JSON strings; the stop line as rcl_interfaces/Log INFO.
    assert json.loads(msgs["/postgrasp/stop"][0][1].data) == log.stop
    assert [json.loads(m.data)["first"] for _, m in msgs["/postgrasp/plan"]] == [p["first"] for p in log.plans]
    assert json.loads(msgs["/postgrasp/meta"][0][1].data)["target"] == [10.0, 5.0]
    rosout = msgs["/rosout"][0][1]
    assert rosout.level == 20 and rosout.msg.startswith("stop: success") and rosout.name == "postgrasp"


def test_the_pose_is_the_palm_to_object_rotation(sim_log, tmp_path):
    """tilt about palm x, rotation about palm z (a rotation vector, degrees), as a unit quaternion in /tf."""
    log = read_log(sim_log)
    export_ros2(log, tmp_path / "bag")
    msgs, _ = read_bag(tmp_path / "bag")
    assert log.meta["axes"] == ["tilt", "rotation"]
    for (_, tf), (_, ps), o in zip(msgs["/tf"], msgs["/postgrasp/object_pose"], log.observations):
        (tr,) = tf.transforms
        assert (tr.header.frame_id, tr.child_frame_id, ps.header.frame_id) == ("palm", "object", "palm")
        q = tr.transform.rotation
        rv = np.radians([o["pose"][0], 0.0, o["pose"][1]])  # (x, y, z)
        angle = np.linalg.norm(rv)
        assert math.isclose(q.w, math.cos(angle / 2), abs_tol=1e-12)
        np.testing.assert_allclose([q.x, q.y, q.z], rv / max(angle, 1e-300) * math.sin(angle / 2), atol=1e-12)
        assert (ps.pose.orientation.x, ps.pose.orientation.z) == (q.x, q.z)
        assert tr.transform.translation.z == ps.pose.position.z == 0.07  # the object 70 mm above the palm
    k, last = msgs["/tf"][-1][1].transforms[0].transform.rotation, log.observations[-1]["pose"]
    assert k.x > 0 and k.z > 0 and last[0] > 9  # tilted +9°, rotated +5.5°: positive about x and z
    tq = msgs["/postgrasp/target_pose"][0][1].pose.orientation
    assert math.isclose(2 * math.degrees(math.acos(tq.w)), math.hypot(10, 5), rel_tol=1e-9)


def test_sqlite3_storage_reads_back_the_same(sim_log, tmp_path):
    p = cli("log", "export", str(sim_log), "--ros2", str(tmp_path / "b3"), "--ros2-storage", "sqlite3",
            "--csv", str(tmp_path / "csv"))
    assert p.returncode == 0, p.stderr
    assert sorted(f.name for f in (tmp_path / "b3").iterdir()) == ["b3.db3", "metadata.yaml"]
    assert (tmp_path / "csv" / "steps.csv").is_file()
    msgs, kinds = read_bag(tmp_path / "b3")
    assert kinds == SIM_TOPICS and len(msgs["/tf"]) == len(read_log(sim_log).observations)


def test_rosbags_convert_turns_it_into_a_ros1_bag(sim_log, tmp_path):
    """The issue's third client: ``rosbags-convert`` (it stopped at "Profile is not ros2." on the MCAP log)."""
    from rosbags.rosbag1 import Reader

    export_ros2(read_log(sim_log), tmp_path / "bag")
    p = subprocess.run([sys.executable, "-c", "import sys; from rosbags.convert.cli import main; sys.exit(main())",
                        "--src", str(tmp_path / "bag"), "--dst", str(tmp_path / "ros1.bag")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    with Reader(tmp_path / "ros1.bag") as r:
        counts = {c.topic: c.msgcount for c in r.connections}
    assert counts["/tf"] == len(read_log(sim_log).observations) and counts["/rosout"] == 1


def test_a_log_cut_short_exports_up_to_its_last_step(sim_log, tmp_path):
    raw = sim_log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[: raw.index(b'"k": 4, "stamp"')])  # inside observation 4 (not a fraction: the summary varies)
    log = read_log(cut)
    assert log.truncated and 0 < len(log.observations) < 8
    summary = export_ros2(log, tmp_path / "bag")
    msgs, _ = read_bag(tmp_path / "bag")
    assert summary.counts["/tf"] == len(msgs["/tf"]) == len(log.observations) and "/postgrasp/stop" not in msgs


@pytest.fixture(scope="module")
def hw_log(tmp_path_factory):
    """A ``run`` log through the real SDK on the emulator, 5 % packet loss: servo data and faults."""
    require("dynamixel")
    from servo_emulator import Rig, ServoEmulator, example_hand_dict, free_udp_port, start_positions

    from postgrasp.hardware.config import hand_config_from_dict
    from postgrasp.hardware.runtime import Runtime, make_io
    from postgrasp.io.mcap import EpisodeLogger
    from postgrasp.plants import TablePlant

    udp, emu = free_udp_port(), ServoEmulator([1, 2, 3, 4, 5], seed=5)
    data = example_hand_dict(emu.port, udp)
    hand = hand_config_from_dict(data)
    emu.place(start_positions(hand))
    emu.loss = 0.05
    emu.start()
    rig = Rig(hand, emu, TablePlant(hand.planner, seed=1), udp).start()
    path = tmp_path_factory.mktemp("hw") / "run.mcap"
    try:
        backend, source, _ = make_io(hand)
        rt = Runtime(hand, backend, source, target=(15.0, -8.0))
        rt.logger = EpisodeLogger(path, hand.planner, rt.target, source="run", hand=data, max_steps=rt.max_steps)
        assert rt.run().reason == "success"
    finally:
        rig.stop()
        emu.stop()
    return path


@needs.dynamixel
def test_a_hardware_log_has_joint_states_faults_and_rosout(hw_log, tmp_path):
    log = read_log(hw_log)
    assert log.faults and all(o["present"] is not None for o in log.observations)
    assert main(["log", "export", str(hw_log), "--ros2", str(tmp_path / "bag")]) == 0
    msgs, kinds = read_bag(tmp_path / "bag")
    assert kinds == ROS2_TOPICS
    assert len(msgs["/joint_states"]) == len(log.observations)
    for (_, js), o in zip(msgs["/joint_states"], log.observations):
        np.testing.assert_allclose(js.position, np.radians(o["present"]), atol=1e-12)
        np.testing.assert_allclose(js.effort, np.asarray(o["currents"]) / 1000.0, atol=1e-12)  # A
    last = msgs["/joint_states"][-1][1]
    assert np.abs(np.degrees(last.position) - log.observations[-1]["refs"]).max() < 1.0  # settled on its refs
    faults = [json.loads(m.data) for _, m in msgs["/postgrasp/fault"]]
    assert faults == log.faults
    levels = [m.level for _, m in msgs["/rosout"]]
    assert levels == [30] * len(log.faults) + [20]  # each fault a WARN, the stop (success) INFO
    assert [m.msg for _, m in msgs["/rosout"]][:-1] == [f"step {f['k']}: {f['kind']}: {f['message']}"
                                                      for f in log.faults]
    for topic, v in msgs.items():
        assert all(np.diff([t for t, _ in v]) >= 0), topic


# ----------------------------------------------------------------------------- bad input: one line, exit 2


def _one_line_exit_2(capsys, argv, needle):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    return err[0]


def test_a_folder_that_is_not_empty_is_refused(sim_log, tmp_path, capsys):
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "keep.txt").write_text("mine")
    _one_line_exit_2(capsys, ["log", "export", str(sim_log), "--ros2", str(bag)], "--ros2")
    assert [f.name for f in bag.iterdir()] == ["keep.txt"]
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["log", "export", str(sim_log), "--ros2", str(empty)]) == 0  # an empty one is fine
    assert (empty / "metadata.yaml").is_file() and (empty / "empty.mcap").is_file()


@pytest.mark.parametrize("where, needle", [("file", "exists and is not a folder"),
                                           ("under_file", "is a file, not a folder"),
                                           ("proc", "cannot be written")])
def test_bad_export_paths(sim_log, tmp_path, capsys, where, needle):
    (tmp_path / "f.txt").write_text("x")
    path = {"file": tmp_path / "f.txt", "under_file": tmp_path / "f.txt" / "bag", "proc": Path("/proc/pg-bag")}[where]
    line = _one_line_exit_2(capsys, ["log", "export", str(sim_log), "--ros2", str(path), "--csv",
                                     str(tmp_path / "csv")], needle)
    assert line.startswith("postgrasp log export: error: --ros2 = ")
    assert sorted(f.name for f in tmp_path.iterdir()) == ["f.txt"]


def test_a_log_without_observations_writes_nothing(tmp_path, capsys):
    from postgrasp.io.mcap import EpisodeLogger
    from postgrasp.presets import preset

    empty = tmp_path / "meta-only.mcap"
    EpisodeLogger(empty, preset("paper-2d"), [1.0, 1.0]).close()  # meta, no step
    assert read_log(empty).observations == []
    _one_line_exit_2(capsys, ["log", "export", str(empty), "--ros2", str(tmp_path / "bag"), "--csv",
                              str(tmp_path / "csv")], "has no /postgrasp/observation message")
    assert sorted(f.name for f in tmp_path.iterdir()) == ["meta-only.mcap"]
    with pytest.raises(LogError, match="no /postgrasp/observation"):
        export_ros2(read_log(empty), tmp_path / "bag")
    assert not (tmp_path / "bag").exists()


def test_an_export_needs_an_output_and_a_known_storage(sim_log, tmp_path, capsys):
    _one_line_exit_2(capsys, ["log", "export", str(sim_log)], "--csv DIR and/or --ros2 DIR")
    with pytest.raises(SystemExit) as e:  # argparse's choices: exit 2
        main(["log", "export", str(sim_log), "--ros2", str(tmp_path / "b"), "--ros2-storage", "zip"])
    assert e.value.code == 2
    with pytest.raises(InputError, match="storage"):
        export_ros2(read_log(sim_log), tmp_path / "b", storage="zip")
    assert list(tmp_path.iterdir()) == []
