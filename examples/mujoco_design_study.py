"""The design study of the MuJoCo hand (docs/mujoco.md, "The design study").

Each candidate is a set of ``[plant.options]`` on top of the **old** hand (v1,
examples/mujoco-hand-v1.toml).  For each candidate the script measures

1. the raw strokes: each action of the paper's set repeated 15 times from the
   grasp (references 45° → 0° or 90°), the pose at the end and the drift over
   2 s at constant references there;
2. the drift at constant references over 2 s at the grasp and the largest
   payload held there (as ``postgrasp model check``);
3. the closed loop: the table calibrated from the candidate (20 starts, the
   per-action median, as ``postgrasp calibrate``), then the paper's targets
   (Tables 2 and 3) and a coarse grid, ``--trials`` trials each (as
   ``postgrasp reach``), written as a reach map PNG per candidate.

    python examples/mujoco_design_study.py                      # every candidate, 1 trial
    python examples/mujoco_design_study.py --only v2 --trials 5 # one candidate
    python examples/mujoco_design_study.py --strokes-only       # only step 1 (fast)
    python examples/mujoco_design_study.py --summary --only A B # the docs table's rows from design-study.json
    python examples/mujoco_design_study.py --only soft-mid10-settle3 --write-configs examples/mujoco-v3
                                                                # a candidate as full configs (to calibrate)
    python examples/mujoco_design_study.py --holds [--holds-configs TILT 2D --holds-name NAME]
                                                                # drift and 3x payload at each paper target

The reach study (docs/mujoco.md, "The reach study (v2 -> v3 candidate)") adds candidates on top of v2
(``V2`` below); its result is soft-mid10-settle3, examples/mujoco-2d-calibrated.toml.

Outputs: docs/mujoco/design-<candidate>-{2d,tilt}.png and .json, and
docs/mujoco/design-study.json (every number of the study).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import postgrasp as pg  # noqa: E402
from postgrasp.calibration import calibrate  # noqa: E402
from postgrasp.errors import PlantError  # noqa: E402
from postgrasp.io.config import load_config  # noqa: E402
from postgrasp.plants.mujoco.plant import MujocoPlant  # noqa: E402

#: The paper's targets: Table 2 (single axis) and Table 3 (2-D).
TILT_TARGETS = [[t] for t in (-20.0, -15.0, -10.0, -5.0, 5.0, 10.0, 15.0, 20.0)]
TARGETS_2D = [[10.0, 5.0], [15.0, -8.0], [-10.0, 8.0], [-15.0, -10.0], [20.0, 0.0]]
#: A coarse 2-D grid around them (tilt −20…20 by 5, rotation −10…10 by 5).
GRID_2D = [[t, r] for t in range(-20, 21, 5) for r in range(-10, 11, 5) if (t, r) != (0, 0)]

FINGER_PADDLE = [0.035, 0.025, 0.015]
THUMB_LINKS = [0.04, 0.03, 0.018]

#: The candidates, as options on top of the v1 hand (examples/mujoco-hand-v1.toml).
CANDIDATES: dict[str, dict] = {
    # the old default
    "v1": {},
    # the issue's probe: leaning paddles with a finger pre-stretch, a larger thumb spool
    "lean-spool": {
        "base_y": [-0.078, 0.062, 0.062, 0.062, 0.062],
        "tendon_offset": [-0.00584, -0.005, -0.005, -0.005, -0.005],
        "spool_radius": [0.0095, 0.005, 0.005, 0.005, 0.005],
    },
    # a second thumb-like digit: the middle finger curled over the +y face opposite the thumb (x = 0);
    # index, ring, pinky leaning paddles
    "opposed-middle": {
        "base_x": [0.0, -0.033, 0.0, 0.021, 0.038],
        "base_y": [-0.078, 0.062, 0.078, 0.062, 0.062],
        "link_lengths": [THUMB_LINKS, FINGER_PADDLE, THUMB_LINKS, FINGER_PADDLE, FINGER_PADDLE],
        "link_radius": [0.011, 0.008, 0.011, 0.008, 0.008],
        "flex_stiffness": [[0.02, 0.3, 0.3], [0.05, 0.3, 0.3], [0.02, 0.3, 0.3], [0.05, 0.3, 0.3], [0.05, 0.3, 0.3]],
        "flex_rest": [[-5.0, 35.0, 25.0], [-8.0, 0.0, 0.0], [-5.0, 35.0, 25.0], [-8.0, 0.0, 0.0], [-8.0, 0.0, 0.0]],
        "tendon_offset": [-0.0078, -0.005, -0.0078, -0.005, -0.005],
        "tendon_stiffness": [1200.0, 1000.0, 1200.0, 1000.0, 1000.0],
        "finger_collisions": False,
    },
}
CANDIDATES["balanced"] = {**CANDIDATES["opposed-middle"], "tendon_stiffness": [1200.0, 1000.0, 1200.0, 600.0, 600.0]}
CANDIDATES["index-strong"] = {**CANDIDATES["opposed-middle"], "tendon_offset": [-0.0078, -0.008, -0.0078, -0.005, -0.005]}
CANDIDATES["stiff-paddles"] = {**CANDIDATES["opposed-middle"], "tendon_offset": [-0.0078, -0.008, -0.0078, -0.006, -0.006],
                               "tendon_stiffness": [1200.0, 1500.0, 1200.0, 1500.0, 1500.0]}
CANDIDATES["pre3"] = {**CANDIDATES["opposed-middle"], "tendon_offset": [-0.0078, -0.003, -0.0078, -0.003, -0.003]}
CANDIDATES["pre3-stiff"] = {**CANDIDATES["pre3"], "tendon_stiffness": [1200.0, 1500.0, 1200.0, 1500.0, 1500.0]}
CANDIDATES["pre3-stiff-spring"] = {**CANDIDATES["pre3"], "flex_stiffness": [[0.02, 0.3, 0.3], [0.1, 0.3, 0.3], [0.02, 0.3, 0.3], [0.1, 0.3, 0.3], [0.1, 0.3, 0.3]]}
CANDIDATES["two-left"] = {**CANDIDATES["opposed-middle"], "base_x": [0.0, -0.038, 0.0, -0.020, 0.028]}
CANDIDATES["two-left-b"] = {**CANDIDATES["opposed-middle"], "base_x": [0.0, -0.038, 0.0, -0.020, 0.033],
                            "tendon_offset": [-0.0078, -0.005, -0.0078, -0.005, -0.007]}
CANDIDATES["inner-pinky"] = {**CANDIDATES["opposed-middle"], "base_x": [0.0, -0.033, 0.0, 0.019, 0.034]}
CANDIDATES["stiff-abd"] = {**CANDIDATES["opposed-middle"], "abduction_stiffness": [0.05, 0.3, 0.05, 0.3, 0.3]}
CANDIDATES["stiff-abd-pair"] = {**CANDIDATES["opposed-middle"], "abduction_stiffness": [0.3, 0.05, 0.3, 0.05, 0.05]}
# the pair with 7.5 mm spools (more tilt per motor step)
CANDIDATES["pair-spool"] = {**CANDIDATES["stiff-abd-pair"], "spool_radius": [0.0075, 0.005, 0.0075, 0.005, 0.005]}
CANDIDATES["thumb-spool"] = {**CANDIDATES["stiff-abd-pair"], "spool_radius": [0.0075, 0.005, 0.005, 0.005, 0.005]}
CANDIDATES["drop30"] = {**CANDIDATES["opposed-middle"], "drop_distance": 0.03}

# --- the reach study (issue #13 item 1: [20, 0], [-15, -10] and the creep at the stroke ends), on v2
V2 = CANDIDATES["stiff-abd-pair"]
# the middle finger off the rotation axis (+x / -x): flexing it then also turns the object
CANDIDATES["middle-plus6"] = {**V2, "base_x": [0.0, -0.033, 0.006, 0.021, 0.038]}
CANDIDATES["middle-minus6"] = {**V2, "base_x": [0.0, -0.033, -0.006, 0.021, 0.038]}
# moderate thumb spools
CANDIDATES["thumb-spool-6"] = {**V2, "spool_radius": [0.006, 0.005, 0.005, 0.005, 0.005]}
CANDIDATES["thumb-spool-6.5"] = {**V2, "spool_radius": [0.0065, 0.005, 0.005, 0.005, 0.005]}
# more noslip iterations / a tighter tolerance against the creep at the stroke ends
CANDIDATES["v2-noslip150"] = {**V2, "noslip_iterations": 150}
CANDIDATES["v2-noslip-tol"] = {**V2, "noslip_iterations": 150, "noslip_tolerance": 1e-10}
CANDIDATES["v2-solver100"] = {**V2, "solver_iterations": 100, "noslip_iterations": 150}
# the paddle tips slide over the +y face's upper edge at about -8 deg (negative tilt lowers that edge):
# a taller object (the top 10 mm higher, or 5 mm each way), shorter paddles (tips lower on the face)
CANDIDATES["tall-object"] = {**V2, "object_size": [0.08, 0.05, 0.05], "object_pos": [0.0, 0.0, 0.075]}
CANDIDATES["tall-object-c"] = {**V2, "object_size": [0.08, 0.05, 0.05]}
CANDIDATES["short-paddles"] = {**V2, "link_lengths": [THUMB_LINKS, [0.03, 0.022, 0.013], THUMB_LINKS, [0.03, 0.022, 0.013], [0.03, 0.022, 0.013]]}
# softer, longer-reaching support springs (ring, pinky: half the stiffness, the same force at the grasp)
CANDIDATES["soft-long-support"] = {**V2, "tendon_stiffness": [1200.0, 1000.0, 1200.0, 500.0, 500.0],
                                   "tendon_offset": [-0.0078, -0.005, -0.0078, -0.0076, -0.0076]}
# the pinky (x = 38 mm, 2 mm inside the box's +x end) is the first contact lost at negative tilt:
# a wider object, or ring and pinky moved inwards
CANDIDATES["wide-object"] = {**V2, "object_size": [0.09, 0.05, 0.04]}
CANDIDATES["wide-object-100"] = {**V2, "object_size": [0.10, 0.05, 0.04]}
CANDIDATES["inner-support"] = {**V2, "base_x": [0.0, -0.033, 0.0, 0.016, 0.030]}
# what really loses the paddles at negative tilt: they press with only 2-3 deg of MCP travel left before
# their free equilibrium (tendon against spring), and the object backs off 4 mm in -y when the thumb
# relaxes.  Softer paddle tendons with a longer pre-stretch (the same force at the grasp, 2.5x the travel)
PADDLE_SOFT = {"tendon_stiffness": [1200.0, 1000.0, 1200.0, 400.0, 400.0],
               "tendon_offset": [-0.0078, -0.005, -0.0078, -0.0088, -0.0088]}
CANDIDATES["soft-support"] = {**V2, **PADDLE_SOFT}
CANDIDATES["soft-paddles"] = {**V2, "tendon_stiffness": [1200.0, 400.0, 1200.0, 400.0, 400.0],
                              "tendon_offset": [-0.0078, -0.0088, -0.0078, -0.0088, -0.0088]}
CANDIDATES["soft-paddles-mcp"] = {**CANDIDATES["soft-paddles"],
                                  "flex_stiffness": [[0.02, 0.3, 0.3], [0.02, 0.3, 0.3], [0.02, 0.3, 0.3], [0.02, 0.3, 0.3], [0.02, 0.3, 0.3]]}
# soft paddles with the middle off the axis at +x: flexing it tilts the object negative *and* turns it negative
CANDIDATES["soft-mid6"] = {**CANDIDATES["soft-paddles"], "base_x": [0.0, -0.033, 0.006, 0.021, 0.038]}
CANDIDATES["soft-mid10"] = {**CANDIDATES["soft-paddles"], "base_x": [0.0, -0.033, 0.010, 0.021, 0.038]}
# the drift left at soft-mid10's stroke ends is a slow oscillation (period ~0.25 s) that the settle test
# (pose change between two window ends) misses at a turning point: more joint damping, or longer windows
CANDIDATES["soft-mid10-damp"] = {**CANDIDATES["soft-mid10"], "flex_damping": 0.012}
CANDIDATES["soft-mid10-damp2"] = {**CANDIDATES["soft-mid10"], "flex_damping": 0.012, "abduction_damping": 0.012}
CANDIDATES["soft-mid10-window"] = {**CANDIDATES["soft-mid10"], "settle_window": 0.08, "settle_tol": 0.004}
# the v2 settle test (40 ms windows, 0.002 deg) but three quiet windows in a row (new field settle_windows)
CANDIDATES["soft-mid10-settle3"] = {**CANDIDATES["soft-mid10"], "settle_windows": 3}
CANDIDATES["v2-settle3"] = {**V2, "settle_windows": 3}
# neighbours of the v3 candidate (is it a knife edge?): the middle at 8 and 12 mm, paddle tendons 500 N/m
CANDIDATES["soft-mid8-settle3"] = {**CANDIDATES["soft-mid10-settle3"], "base_x": [0.0, -0.033, 0.008, 0.021, 0.038]}
CANDIDATES["soft-mid12-settle3"] = {**CANDIDATES["soft-mid10-settle3"], "base_x": [0.0, -0.033, 0.012, 0.021, 0.038]}
CANDIDATES["soft500-mid10-settle3"] = {**CANDIDATES["soft-mid10-settle3"],
                                       "tendon_stiffness": [1200.0, 500.0, 1200.0, 500.0, 500.0],
                                       "tendon_offset": [-0.0078, -0.0079, -0.0078, -0.0079, -0.0079]}

STROKES = {"thumb +": 1, "thumb −": 4, "index +": 2, "index −": 5, "middle +": 3, "middle −": 6,
           "a7 (thumb +, index −)": 7, "a8 (thumb −, index +)": 8, "a9 (index +, middle −)": 9,
           "a10 (index −, middle +)": 10}


def configs(options: dict) -> tuple[pg.Config, pg.Config]:
    """The 2-D and the tilt config (the paper's planner, Table 1 effects) on a candidate hand."""
    v1 = load_config(ROOT / "examples" / "mujoco-hand-v1.toml").plant.options
    opts = {**v1, **options}
    out = []
    for task in ("2d", "tilt"):
        cfg = pg.paper_config(task)
        out.append(cfg.replace(name=f"design-{task}", plant=pg.PlantSpec(kind="mujoco", effect_error=0.0, noise_sd=0.1, options=opts)))
    return out[0], out[1]


def strokes(cfg: pg.Config) -> dict:
    """Each action 15 times from the grasp: end pose, object displacement, drift over 2 s there."""
    plant = MujocoPlant.from_config(cfg.replace(plant=replace(cfg.plant, noise_sd=0.0)), seed=0)
    out = {}
    for name, a in STROKES.items():
        plant.reset()
        path, lost = [], None
        for _ in range(15):
            try:
                o = plant.apply(a)
            except PlantError as exc:
                lost = str(exc)
                break
            path.append([round(float(v), 3) for v in o.info["angles"][:2]])
        rec = {"path": path, "lost": lost}
        if lost is None:
            a0 = o.info["angles"]
            rec["drift_2s"] = round(float(np.max(np.abs(plant.hold(2.0).info["angles"] - a0))), 5)
            rec["displacement_mm"] = round(float(o.info["displacement"]), 2)
        out[name] = rec
    return out


def grasp_check(cfg: pg.Config) -> dict:
    """Forces at the grasp, drift over 2 s at constant references, largest payload held (as model check)."""
    plant = MujocoPlant.from_config(cfg.replace(plant=replace(cfg.plant, noise_sd=0.0)), seed=0)
    obs = plant.reset()
    start = plant.save_state()
    drift = float(np.max(np.abs(plant.hold(2.0).info["angles"])))
    held = 1.0
    for x in (1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0):
        plant.restore_state(start)
        plant.set_payload(x)
        try:
            plant.hold(0.5)
            if plant.apply(0).info["palm_contact"]:
                break
        except PlantError:
            break
        held = x
    plant.set_payload(1.0)
    return {"normal_force": np.round(obs.info["normal_force"], 3).tolist(), "margin": round(float(obs.info["margin"]), 2),
            "drift_2s": round(drift, 5), "payload_held": held}


def closed_loop(cfg2: pg.Config, cfgt: pg.Config, trials: int, grid: bool) -> dict:
    """Calibrate (20 starts), then the paper's targets (and the grid) in closed loop."""
    from postgrasp.reach import run_reach, summarize

    t0 = time.perf_counter()
    res = calibrate(MujocoPlant.from_config(cfg2, seed=0), cfg2, starts=20, walk=4, seed=0)
    cal2 = res.to_config(cfg2)
    calt = cfgt.replace(effects=pg.EffectTable(res.mu[:, :1], axes=("tilt",)))
    out = {"mu": np.round(res.mu, 3).tolist(), "calibration_s": round(time.perf_counter() - t0, 1)}
    for key, cfg, targets in (("2d", cal2, TARGETS_2D + (GRID_2D if grid else [])), ("tilt", calt, TILT_TARGETS)):
        recs = run_reach(cfg, [np.array(t) for t in targets], trials, seed=1)
        out[key] = {"records": recs, "summary": summarize(recs)}
    return out


def target_holds(path: Path, targets: list, seed: int = 1) -> list[dict]:
    """Drive the hand of a calibrated config to each target (one episode), then hold there.

    The drift over 2 s at constant references, and whether the object stays held at 3x its mass
    (0.5 s at the heavier payload, then one zero action: in the fingers, off the palm).
    """
    cfg = load_config(path)
    planner = pg.Planner(cfg)
    plant = MujocoPlant.from_config(cfg, seed=0)
    out = []
    for tgt in targets:
        rec = {"target": tgt}
        try:
            ep = pg.run_episode(planner, plant, tgt, seed=seed)
        except PlantError as exc:
            out.append({**rec, "lost": str(exc)})
            continue
        a0 = plant.angles()
        state = plant.save_state()
        drift = float(np.max(np.abs(plant.hold(2.0).info["angles"] - a0)))
        plant.restore_state(state)
        plant.set_payload(3.0)
        try:
            plant.hold(0.5)
            held = not plant.apply(0).info["palm_contact"]
        except PlantError:
            held = False
        plant.set_payload(1.0)
        out.append({**rec, "success": bool(ep.success), "steps": ep.steps, "pose": np.round(a0, 2).tolist(),
                    "motors": ep.motors[-1].tolist(), "drift_2s": round(drift, 5), "holds_3x": held})
    return out


def summary_row(name: str, rec: dict) -> str:
    """candidate | thumb stroke tilt (+ / -) | worst drift at a stroke end | strokes lost | payload | paper 2-D | tilt"""
    st = rec["strokes"]

    def end(key):
        r = st[key]
        tilt = f"{r['path'][-1][0]:+.1f}" if r["path"] else "—"
        return tilt + (f" (lost at step {len(r['path']) + 1})" if r["lost"] else "")

    kept = {k: r["drift_2s"] for k, r in st.items() if not r["lost"]}
    worst = max(kept, key=kept.get)
    lost = [k.split(" (")[0] for k, r in st.items() if r["lost"]]
    score = lambda key: f"{rec[key][0]}/{rec[key][1]}" if key in rec else "—"  # noqa: E731
    return (f"| {name} | {end('thumb +')} / {end('thumb −')} | {kept[worst]:.4f}° ({worst.split(' (')[0]}) | "
            f"{', '.join(lost) if lost else 'none'} | {rec['grasp']['payload_held']:g}× | {score('paper_2d')} | "
            f"{score('paper_tilt')} |")


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(v)


def write_configs(name: str, prefix: str) -> list[Path]:
    """A candidate as full configs: examples/mujoco-v2-{2d,tilt}.toml with the candidate's every hand option."""
    from postgrasp.plants.mujoco import HandParams

    v1 = load_config(ROOT / "examples" / "mujoco-hand-v1.toml").plant.options
    opts = HandParams.from_options({**v1, **CANDIDATES[name]}).as_options()
    block = "[plant.options]\n" + "".join(f"{k} = {_toml(v)}\n" for k, v in opts.items())
    out = []
    for task in ("2d", "tilt"):
        head, sep, _ = (ROOT / "examples" / f"mujoco-{task}.toml").read_text().partition("\n[plant.options]\n")
        assert sep, "examples/mujoco-{task}.toml has no [plant.options] table"
        stem = Path(prefix).name
        head = head.replace(f'name = "mujoco-{task}"', f'name = "{stem}-{task}"')
        head = head.replace(f"examples/mujoco-{task}.toml", f"{prefix}-{task}.toml")
        head = head.replace(f"examples/mujoco-{task}-calibrated.toml",
                            f"{prefix}-candidate{'' if task == '2d' else '-tilt'}.toml")
        text = (f"# Candidate {name} of examples/mujoco_design_study.py (docs/mujoco.md, the design study), written by\n"
                f"#   python examples/mujoco_design_study.py --only {name} --write-configs {prefix}\n" + head + "\n" + block)
        path = ROOT / f"{prefix}-{task}.toml"
        path.write_text(text)
        out.append(path)
    return out


def paper_score(doc: dict, key: str, targets: list) -> tuple[int, int]:
    keys = {tuple(t) for t in targets}
    recs = [r for r in doc[key]["records"] if tuple(r["target"]) in keys]
    return sum(r["success"] for r in recs), len(recs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", help="candidates to run (default all)")
    ap.add_argument("--trials", type=int, default=1)
    ap.add_argument("--no-grid", action="store_true", help="only the paper's targets")
    ap.add_argument("--strokes-only", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "docs" / "mujoco"))
    ap.add_argument("--holds", action="store_true",
                    help="only: drift and 3x payload at each paper target, with the committed calibrated tables")
    ap.add_argument("--holds-configs", nargs=2, metavar=("TILT", "TWO_D"),
                    default=["examples/mujoco-tilt-calibrated.toml", "examples/mujoco-2d-calibrated.toml"],
                    help="the calibrated tilt and 2-D configs for --holds (default: the default hand's)")
    ap.add_argument("--holds-name", default="target-holds", help="--holds writes OUT/<name>.json")
    ap.add_argument("--summary", action="store_true",
                    help="only: print the study table's rows for the --only candidates from OUT/design-study.json")
    ap.add_argument("--write-configs", metavar="PREFIX",
                    help="only: write the first --only candidate as PREFIX-2d.toml and PREFIX-tilt.toml (every hand "
                         "option explicit, the paper planner with Table 1; calibrate them with postgrasp calibrate)")
    args = ap.parse_args(argv)
    from postgrasp.reach import reach_png

    outdir = Path(args.out)
    names = args.only or list(CANDIDATES)
    if args.summary:
        study = json.loads((outdir / "design-study.json").read_text())
        for name in names:
            print(summary_row(name, study[name]))
        return 0
    if args.write_configs:
        for path in write_configs(names[0], args.write_configs):
            print(f"wrote {path}")
        return 0
    if args.holds:
        rows = target_holds(ROOT / args.holds_configs[0], TILT_TARGETS)
        rows += target_holds(ROOT / args.holds_configs[1], TARGETS_2D)
        print("| target | converged (steps) | pose (tilt, rotation, twist) | references | drift in 2 s | holds 3x mass |")
        print("|---|---|---|---|---|---|")
        for r in rows:
            if "lost" in r:
                print(f"| {r['target']} | grasp lost: {r['lost'][:70]} | | | | |")
                continue
            print(f"| {r['target']} | {'yes' if r['success'] else 'no'} ({r['steps']}) | {r['pose']} | "
                  f"{[round(m) for m in r['motors']]} | {r['drift_2s']:.4f}° | {'yes' if r['holds_3x'] else 'no'} |")
        (outdir / f"{args.holds_name}.json").write_text(json.dumps(rows, indent=1) + "\n")
        return 0
    study_path = outdir / "design-study.json"
    study = json.loads(study_path.read_text()) if study_path.exists() else {}
    for name in names:
        cfg2, cfgt = configs(CANDIDATES[name])
        t0 = time.perf_counter()
        rec = {"options": CANDIDATES[name], "strokes": strokes(cfg2), "grasp": grasp_check(cfg2)}
        print(f"== {name}: grasp {rec['grasp']}")
        for s, r in rec["strokes"].items():
            end = r["path"][-1] if r["path"] else [0.0, 0.0]
            extra = f"lost: {r['lost'][:60]}" if r["lost"] else f"drift {r['drift_2s']:.4f}°, moved {r['displacement_mm']} mm"
            print(f"   {s:24s} -> tilt {end[0]:+7.2f}°, rotation {end[1]:+7.2f}°  ({extra})")
        if not args.strokes_only:
            cl = closed_loop(cfg2, cfgt, args.trials, grid=not args.no_grid)
            rec["closed_loop"] = {"mu": cl["mu"], "calibration_s": cl["calibration_s"],
                                  "2d": cl["2d"]["summary"], "tilt": cl["tilt"]["summary"]}
            s2, n2 = paper_score(cl, "2d", TARGETS_2D)
            st, nt = paper_score(cl, "tilt", TILT_TARGETS)
            rec["paper_2d"], rec["paper_tilt"] = [s2, n2], [st, nt]
            print(f"   paper targets converged: 2-D {s2}/{n2}, tilt {st}/{nt}")
            for key, cfg in (("2d", cfg2), ("tilt", cfgt)):
                doc = {"config": f"{name}", "plant": "mujoco", "horizon": cfg.horizon, "threshold": cfg.task.threshold,
                       "noise_sd": 0.1, "axes": list(cfg.effects.axes), "trials": args.trials, "seed": 1,
                       "records": cl[key]["records"], "summary": cl[key]["summary"]}
                (outdir / f"design-{name}-{key}.json").write_text(json.dumps(doc, indent=1) + "\n")
                (outdir / f"design-{name}-{key}.png").write_bytes(
                    reach_png(doc, f"candidate {name}: {'2-D' if key == '2d' else 'tilt'}, calibrated table, H = 3"))
        rec["seconds"] = round(time.perf_counter() - t0, 1)
        study[name] = rec
        study_path.write_text(json.dumps(study, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
