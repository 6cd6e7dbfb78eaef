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
                    "/postgrasp/timing", "/postgrasp/stop", "/postgrasp/log"}


def test_a_log_cut_anywhere_reads_up_to_its_last_complete_step(tmp_path):
    path = tmp_path / "sim.mcap"
    ep, _ = _simulate(path)
    raw = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    previous = -1
    for n in range(len(raw) // 3, len(raw), max(1, len(raw) // 60)):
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
