"""The heavy-object configs of docs/mujoco.md ("Grasp margin (item 3)", v2) are the default hand with
only the object mass changed, and their results files say what the docs say."""
import json
from pathlib import Path

import pytest

from postgrasp.io.config import load_config

ROOT = Path(__file__).resolve().parents[1]
V2 = sorted(p.name for p in (ROOT / "examples").glob("mujoco-*-v2-*.toml"))


@pytest.mark.parametrize("name", V2)
def test_v2_heavy_config_is_the_default_hand_with_another_mass(name):
    cfg = load_config(ROOT / "examples" / name)
    base = load_config(ROOT / "examples" / ("mujoco-v2-tilt-calibrated.toml" if "-tilt-" in name else "mujoco-v2-2d-calibrated.toml"))
    opts, ref = dict(cfg.plant.options), dict(base.plant.options)
    mass = {"100g": 0.1, "250g": 0.25}[name.split("-v2-")[1][:4]]
    assert opts.pop("object_mass") == pytest.approx(mass)
    ref.pop("object_mass")
    assert opts == ref


def test_v2_heavy_results_totals():
    def totals(stem):
        records = json.loads((ROOT / "docs" / "mujoco" / f"{stem}.json").read_text())["records"]
        return sum(r["success"] for r in records), sum(r["outcome"] == "slip" for r in records)
    assert totals("heavy-v2-250g-own") == (60, 0)
    assert totals("heavy-v2-tilt-250g-own") == (60, 20)
    assert totals("heavy-v2-tilt-250g-margin-model") == (70, 10)
    assert totals("heavy-v2-tilt-100g-table40") == (80, 0)


V3 = sorted(p.name for p in (ROOT / "examples").glob("mujoco-*-v3-*.toml"))


@pytest.mark.parametrize("name", V3)
def test_v3_heavy_config_is_the_default_hand_with_another_mass(name):
    from postgrasp.plants.mujoco import HandParams

    cfg = load_config(ROOT / "examples" / name)
    opts = dict(cfg.plant.options)
    mass = {"100g": 0.1, "250g": 0.25}[name.split("-v3-")[1][:4]]
    assert opts.pop("object_mass") == pytest.approx(mass)
    ref = HandParams().as_options()
    ref.pop("object_mass")
    assert HandParams.from_options({**opts, "object_mass": mass}) == HandParams.from_options({**ref, "object_mass": mass})


def test_v3_heavy_results_totals():
    def totals(*stems):
        out = [0, 0]
        for stem in stems:
            records = json.loads((ROOT / "docs" / "mujoco" / f"{stem}.json").read_text())["records"]
            out[0] += sum(r["success"] for r in records)
            out[1] += sum(r["outcome"] == "slip" for r in records)
        return tuple(out)
    # docs/mujoco.md, "Grasp margin", on the default hand (v3): per mass, tilt + 2-D
    assert totals("heavy-v3-tilt-100g-own", "heavy-v3-100g-own") == (160, 0)
    assert totals("heavy-v3-tilt-250g-own", "heavy-v3-250g-own") == (130, 30)
    assert totals("heavy-v3-tilt-250g-margin-walk10", "heavy-v3-250g-margin-walk10") == (130, 30)
    assert totals("heavy-v3-tilt-250g-finger-margin", "heavy-v3-250g-finger-margin") == (120, 0)
    assert totals("heavy-v3-tilt-250g-finger-state", "heavy-v3-250g-finger-state") == (118, 15)
