import json
import subprocess
import sys

import pytest

from postgrasp.studies import horizon_specs
from postgrasp.trials import source_hash


def test_horizons_share_seed_streams():
    specs = horizon_specs([1, 3, 6], repeats=2, seed=0, trials=2)
    assert len(specs) == 2 * (6 + 5) * 2 * 3
    by_h = {H: {(s.task, s.target, s.key) for s in specs if s.horizon == H} for H in (1, 3, 6)}
    assert by_h[1] == by_h[3] == by_h[6]


@pytest.mark.slow
def test_study_horizon_cli(tmp_path):
    out = tmp_path / "h"
    cmd = [sys.executable, "-m", "postgrasp", "study", "horizon", "--horizons", "1", "3", "5", "--trials", "2",
           "--out", str(out), "--workers", "2"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    doc = json.loads((out / "horizon_study.json").read_text())
    assert doc["horizons"] == [1, 3, 5] and doc["episodes"] == 2 * 11 * 3
    rows = {(r["task"], r["horizon"]): r for r in doc["rows"]}
    assert set(rows) == {(t, h) for t in ("tilt", "2d") for h in (1, 3, 5)}
    for r in rows.values():
        assert r["latency_ms"]["median"] > 0 and r["latency_ms"]["p99"] >= r["latency_ms"]["median"]
        assert 0 <= r["success_rate"]["mean"] <= 1
    assert (out / "horizon_study.png").read_bytes()[:4] == b"\x89PNG"
    assert "| 2d | 5 |" in (out / "horizon_study.md").read_text()
    # a rerun with the same arguments resumes from the saved trials, with the same numbers
    q = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert q.returncode == 0
    doc2 = json.loads((out / "horizon_study.json").read_text())
    strip = lambda d: [{k: v for k, v in r.items() if k != "latency_ms"} for r in d["rows"]]  # noqa: E731
    assert strip(doc) == strip(doc2)
    assert f"reusing 66 of 66 trials from {out / 'trials.jsonl'}" in q.stderr
    assert doc2["provenance"]["source"] == source_hash()
    # a store of the same settings written by other code (another source hash) is not reused: said, and redone
    store = out / "trials.jsonl"
    lines = store.read_text().splitlines()
    lines[0] = json.dumps(dict(json.loads(lines[0]), signature="0" * 16, source="feedfacefeedface"))
    store.write_text("\n".join(lines) + "\n")
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "reusing" not in r.stderr
    assert (f"postgrasp study horizon: {store} holds trials of these settings from other code (source "
            f"feedfacefeedface, now {source_hash()}): starting over") in r.stderr
    assert json.loads(store.read_text().splitlines()[0])["source"] == source_hash()
    assert strip(json.loads((out / "horizon_study.json").read_text())) == strip(doc)


def test_study_bad_input(tmp_path):
    for args, needle in ((["--horizons", "0"], "--horizons"), (["--workers", "0"], "--workers"),
                         (["--executor", "spark"], "--executor"), (["--horizons", "9", "--search", "exhaustive"], "exhaustive")):
        p = subprocess.run([sys.executable, "-m", "postgrasp", "study", "horizon", *args, "--out", str(tmp_path / "x")],
                           capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and needle in p.stderr and len(p.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "x").exists()
