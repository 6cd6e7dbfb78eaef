"""MCAP episode logs: writing per step, reading back (also cut short), schemas, summary, CSV, figure."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

pytest.importorskip("mcap")

from servo_emulator import hang_guard  # noqa: E402, F401 (autouse)

from postgrasp import Planner, TablePlant, paper_config, run_episode  # noqa: E402
from postgrasp.io.mcap import (  # noqa: E402
    TOPICS,
    EpisodeLogger,
    LogError,
    export_csv,
    log_episode,
    read_log,
    summary_text,
)
from postgrasp.io.scene import frame_transform  # noqa: E402
from postgrasp.metrics import episode_metrics  # noqa: E402


def _simulate(path, target=(15.0, -8.0), seed=3):
    cfg = paper_config("2d")
    planner = Planner(cfg)
    plant = TablePlant(cfg, seed=seed)
    with EpisodeLogger(path, cfg, target, source="simulate", seed=seed) as log:
        ep = run_episode(planner, plant, target, seed=seed, on_step=log.on_step)
        log.finish_episode(ep)
    return ep, cfg


def test_simulate_log_round_trips_to_the_same_episode(tmp_path):
    path = tmp_path / "sim.mcap"
    ep, cfg = _simulate(path)
    log = read_log(path)
    assert log.complete and log.meta["source"] == "simulate" and log.meta["seed"] == 3
    back, cfg2 = log_episode(log)
    np.testing.assert_allclose(back.poses, ep.poses)
    np.testing.assert_allclose(back.motors, ep.motors)
    assert back.actions.tolist() == ep.actions.tolist()
    np.testing.assert_allclose(back.costs, ep.costs)
    np.testing.assert_allclose(back.terms, ep.terms)
    assert back.success == ep.success and back.reason == ep.reason
    assert episode_metrics(back) == episode_metrics(ep)
    assert log.stop["metrics"] == episode_metrics(ep).as_dict()
    assert cfg2.actions.names == cfg.actions.names


def test_messages_match_their_json_schemas(tmp_path):
    jsonschema = pytest.importorskip("jsonschema")
    from mcap.reader import make_reader

    path = tmp_path / "sim.mcap"
    _simulate(path)
    seen = set()
    with open(path, "rb") as fh:
        reader = make_reader(fh)  # the seeking reader: a complete file has its summary
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count > 0
        for schema, channel, message in reader.iter_messages():
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            doc = json.loads(message.data)
            jsonschema.validate(doc, json.loads(schema.data))
            assert json.loads(schema.data) == TOPICS[channel.topic]
            seen.add(channel.topic)
    assert seen == {"/postgrasp/meta", "/postgrasp/observation", "/postgrasp/plan", "/postgrasp/command",
                    "/postgrasp/timing", "/postgrasp/stop", "/postgrasp/log", "/postgrasp/tf", "/postgrasp/scene"}


def test_a_log_cut_anywhere_reads_up_to_its_last_complete_step(tmp_path):
    path = tmp_path / "sim.mcap"
    ep, _ = _simulate(path)
    raw = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    previous = -1
    first = raw.index(b'"child_frame_id": "object"')  # in the transform written right after observation 0
    for n in range(first, len(raw), max(1, len(raw) // 60)):
        cut.write_bytes(raw[:n])
        log = read_log(cut)
        assert not log.complete
        back, _ = log_episode(log)
        K = back.steps
        assert K >= previous  # more bytes, never fewer steps
        previous = K
        np.testing.assert_allclose(back.poses, ep.poses[: K + 1])
        assert back.actions.tolist() == ep.actions[:K].tolist()
        assert "cut short" in summary_text(log) or log.stop is not None


def test_not_a_log(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"\x89MCAP0\r\nnope")
    with pytest.raises(LogError):
        read_log(bad)


def test_summary_and_csv(tmp_path):
    path = tmp_path / "sim.mcap"
    ep, _ = _simulate(path)
    text = summary_text(read_log(path))
    m = episode_metrics(ep)
    assert f"steps {m.steps}, final error {m.final_error:.3f}°" in text and "stop: success" in text
    files = export_csv(read_log(path), tmp_path / "csv")
    with open(files[0], newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == ep.steps + 1
    assert [int(r["action"]) for r in rows[:-1]] == ep.actions.tolist() and rows[-1]["action"] == ""
    np.testing.assert_allclose([float(r["pose_tilt"]) for r in rows], ep.poses[:, 0])
    np.testing.assert_allclose([float(r["cost_pose_error"]) for r in rows[:-1]], ep.terms[:, 0])


def test_plot_from_a_log(tmp_path):
    from postgrasp.plots import figure_png

    path = tmp_path / "sim.mcap"
    _simulate(path)
    ep, cfg = log_episode(read_log(path))
    assert figure_png(ep, cfg)[:8] == b"\x89PNG\r\n\x1a\n"


def test_episode_with_no_steps_is_logged(tmp_path):
    path = tmp_path / "zero.mcap"
    ep, _ = _simulate(path, target=(0.5, 0.0))
    assert ep.steps == 0
    log = read_log(path)
    back, _ = log_episode(log)
    assert back.steps == 0 and back.poses.shape == (1, 2) and back.success


def test_meta_with_odd_toml_values_is_still_json(tmp_path):
    import datetime

    cfg = paper_config("2d")
    path = tmp_path / "odd.mcap"
    with EpisodeLogger(path, cfg, [1.0, 2.0], hand={"when": datetime.date(2026, 1, 2), "x": float("nan")},
                       seed=np.int64(3)) as log:
        log.finish("max_steps", "none", extra={"held": np.array([1.0, np.inf])})
    L = read_log(path)
    assert L.meta["hand"] == {"when": "2026-01-02", "x": None} and L.meta["seed"] == 3
    assert L.stop["held"] == [1.0, None]


# ----------------------------------------------------------------------------- Foxglove's 3D panel from the file


def _messages(path):
    """(topic, schema name, schema encoding, message encoding, log time, JSON doc) of every message, in order."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        return [(c.topic, s.name, s.encoding, c.message_encoding, m.log_time, json.loads(m.data), json.loads(s.data))
                for s, c, m in make_reader(fh).iter_messages(log_time_order=False)]


def test_the_log_carries_foxglove_transforms_and_the_scene(tmp_path):
    jsonschema = pytest.importorskip("jsonschema")
    path = tmp_path / "sim.mcap"
    ep, _ = _simulate(path)
    msgs = _messages(path)
    by = {}
    for topic, name, s_enc, m_enc, t, doc, schema in msgs:
        by.setdefault(topic, []).append((t, doc))
        if topic in ("/postgrasp/tf", "/postgrasp/scene"):
            assert (name, s_enc, m_enc) == ({"/postgrasp/tf": "foxglove.FrameTransform",
                                              "/postgrasp/scene": "foxglove.SceneUpdate"}[topic], "jsonschema", "json")
            assert schema["title"] == name
            jsonschema.validate(doc, schema)  # the schema record written into the file
    assert [m[0] for m in msgs[:2]] == ["/postgrasp/meta", "/postgrasp/scene"]  # the scene first, at the meta's time
    assert msgs[0][4] == msgs[1][4]
    (t_scene, scene), = by["/postgrasp/scene"]
    assert [(e["id"], e["frame_id"], e["frame_locked"], e["lifetime"]) for e in scene["entities"]] == [
        ("palm", "palm", True, {"sec": 0, "nsec": 0}), ("object", "object", True, {"sec": 0, "nsec": 0})]
    assert [e["cubes"][0]["size"] for e in scene["entities"]] == [{"x": 0.11, "y": 0.18, "z": 0.02},
                                                                  {"x": 0.08, "y": 0.05, "z": 0.04}]
    assert scene["entities"][0]["timestamp"] == {"sec": t_scene // 10**9, "nsec": t_scene % 10**9}
    obs, tfs = by["/postgrasp/observation"], by["/postgrasp/tf"]
    assert len(tfs) == len(obs) == ep.steps + 1
    for (t_obs, o), (t_tf, tf) in zip(obs, tfs):
        assert t_tf == t_obs and tf["timestamp"] == {"sec": t_tf // 10**9, "nsec": t_tf % 10**9}  # the log's time
        assert abs(o["stamp"] * 1e9 - t_obs) < 1e3
        assert (tf["parent_frame_id"], tf["child_frame_id"], tf["translation"]) == (
            "palm", "object", {"x": 0.0, "y": 0.0, "z": 0.07})
        v = np.radians([o["pose"][0], 0.0, o["pose"][1]])  # (tilt, rotation) about palm (x, z): axis-angle
        angle = np.linalg.norm(v)
        want = (0.0, 0.0, 0.0, 1.0) if angle == 0 else (*(v / angle * np.sin(angle / 2)), np.cos(angle / 2))
        q = tf["rotation"]
        assert (q["x"], q["y"], q["z"], q["w"]) == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize("pose,q", [
    ([90.0, 0.0], (2 ** -0.5, 0.0, 0.0, 2 ** -0.5)),  # tilt: about palm x
    ([0.0, 90.0], (0.0, 0.0, 2 ** -0.5, 2 ** -0.5)),  # rotation: about palm z
    ([30.0, 40.0], (0.6 * np.sin(np.radians(25)), 0.0, 0.8 * np.sin(np.radians(25)), np.cos(np.radians(25)))),
    ([0.0, 0.0], (0.0, 0.0, 0.0, 1.0)),
])
def test_the_transform_of_a_known_pose(tmp_path, pose, q):
    """Axis-angle: (30°, 0, 40°) is 50° about (0.6, 0, 0.8), so q = (0.6 sin 25°, 0, 0.8 sin 25°, cos 25°)."""
    path = tmp_path / "pose.mcap"
    cfg = paper_config("2d")  # axes (tilt, rotation)
    with EpisodeLogger(path, cfg, [0.0, 0.0]) as log:
        log.observation(0, pose, [45.0] * 5, stamp=1_700_000_000.25)
        log.finish("max_steps", "test")
    tfs = [(t, doc) for topic, *_, t, doc, _ in _messages(path) if topic == "/postgrasp/tf"]
    assert len(tfs) == 1
    t, tf = tfs[0]
    assert t == 1_700_000_000_250_000_000 and tf["timestamp"] == {"sec": 1_700_000_000, "nsec": 250_000_000}
    r = tf["rotation"]
    assert (r["x"], r["y"], r["z"], r["w"]) == pytest.approx(q, abs=1e-12)
    assert frame_transform(cfg.effects.axes, [float("nan"), 1.0], t) is None  # a pose with a hole: no transform
    assert frame_transform(cfg.effects.axes, [None, 1.0], t) is None


def test_the_foxglove_schemas_are_the_sdk_definitions():
    """Every type of the two JSON schemas has the fields, kinds and enum values of foxglove-sdk's own definitions."""
    messages = pytest.importorskip("foxglove.messages")
    descriptor_pb2 = pytest.importorskip("google.protobuf.descriptor_pb2")
    from google.protobuf.descriptor_pb2 import FieldDescriptorProto as F

    from postgrasp.io.scene import FOXGLOVE_TYPES

    sdk: dict[str, list] = {}
    for cls in (messages.FrameTransform, messages.SceneUpdate):
        for f in descriptor_pb2.FileDescriptorSet.FromString(cls.get_schema().data).file:
            for m in f.message_type:
                enums = {e.name: tuple(v.name for v in sorted(e.value, key=lambda v: v.number)) for e in m.enum_type}
                sdk[f"{f.package}.{m.name}"] = (m, enums)
    scalar = {F.TYPE_DOUBLE: "number", F.TYPE_FLOAT: "number", F.TYPE_UINT32: "integer", F.TYPE_FIXED32: "integer",
              F.TYPE_BOOL: "boolean", F.TYPE_STRING: "string", F.TYPE_BYTES: "bytes"}
    special = {".google.protobuf.Timestamp": "time", ".google.protobuf.Duration": "duration"}
    used = set()

    def walk(name):
        used.add(name)
        msg, enums = sdk[name]
        kinds = []
        for fl in msg.field:
            if fl.type == F.TYPE_ENUM:
                kind = enums[fl.type_name.rsplit(".", 1)[1]]
            elif fl.type == F.TYPE_MESSAGE:
                kind = special.get(fl.type_name) or fl.type_name.lstrip(".")
                if kind not in ("time", "duration"):
                    walk(kind)
            else:
                kind = scalar[fl.type]
            kinds.append((fl.name, kind + "[]" if fl.label == F.LABEL_REPEATED else kind))
        assert tuple(kinds) == FOXGLOVE_TYPES[name], name

    walk("foxglove.FrameTransform")
    walk("foxglove.SceneUpdate")
    assert used == set(FOXGLOVE_TYPES)


def test_the_log_records_the_source_hash_next_to_the_version(tmp_path):
    from mcap.reader import make_reader

    from postgrasp import __version__
    from postgrasp.trials import source_hash

    path = tmp_path / "sim.mcap"
    _simulate(path)
    meta = read_log(path).meta
    assert meta["version"] == __version__ and meta["source_hash"] == source_hash() and meta["source"] == "simulate"
    with open(path, "rb") as fh:
        assert make_reader(fh).get_header().library == f"postgrasp {__version__} source {source_hash()}"
