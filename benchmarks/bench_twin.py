"""The MuJoCo twin end to end: hand calibrate through the servos, against postgrasp calibrate; run on its table.

What it does, every step a real command in its own process:

1. ``postgrasp twin --plant mujoco`` (the MuJoCo hand v2, the default when this was measured, planner ``examples/mujoco-v2-2d.toml``,
   noise 0.1°) as a subprocess, the example hand config pointed at its pty;
2. ``postgrasp hand calibrate --starts N --seed S`` through the emulated servos and the UDP stream
   (``--probe-start walk``, the default; ``--probe-start restore`` to measure the old path);
3. ``postgrasp calibrate --config examples/mujoco-v2-2d.toml --starts N --seed S``: the offline table
   (the simulator's snapshots) with the same plan;
4. the noise floor: the offline calibration against itself with another seed (seed S+1: other walks
   and other observation noise), so "within the noise" has a number;
5. ``postgrasp run`` with the hand-calibrated table on a fresh twin (twin seeds 1..T) at each of
   docs/mujoco.md's in-reach 2-D targets ([10, 5], [15, −8], [−10, 8]).

It prints Markdown: per table entry the hand and offline values, their difference and the floor's;
per target and twin seed the outcome, steps and final error; and a summary line.  ``--json FILE``
writes all of it.

    nice python benchmarks/bench_twin.py                       # 20 starts, 3 twin seeds: ~3 min on 2 cores
    nice python benchmarks/bench_twin.py --starts 10 --twin-seeds 1 --json twin.json
"""

from __future__ import annotations

import argparse
import json
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from servo_emulator import TwinProcess, example_hand_dict, free_udp_port  # noqa: E402

PLANNER = ROOT / "examples" / "mujoco-v2-2d.toml"
#: docs/mujoco.md's in-reach 2-D targets ([−15, −10] slips, [20, 0] is out of reach).
TARGETS = ((10.0, 5.0), (15.0, -8.0), (-10.0, 8.0))


def cli(*args: str, timeout: float = 1800.0) -> subprocess.CompletedProcess:
    env = {"PYTHONPATH": str(ROOT / "src")}
    import os

    return subprocess.run([sys.executable, "-m", "postgrasp", *args], capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **env})


def twin_hand(planner: Path) -> dict:
    # A loaded machine may take a while per MuJoCo motion: generous watchdog and settle timeout.
    data = example_hand_dict("/dev/null", free_udp_port(), safety={"watchdog_ms": 2000.0},
                             runtime={"settle_timeout_ms": 5000.0})
    data["planner"] = {"file": str(planner)}
    return data


def load_mu(path: Path) -> np.ndarray:
    from postgrasp.io.config import load_config

    return load_config(path).effects.mu


def offline(folder: Path, starts: int, walk: int, seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    out, js = folder / f"offline-{seed}.toml", folder / f"offline-{seed}.json"
    t0 = time.perf_counter()
    r = cli("calibrate", "--config", str(PLANNER), "--starts", str(starts), "--walk", str(walk), "--seed", str(seed),
            "--quiet", "--out", str(out), "--json", str(js))
    if r.returncode != 0:
        raise SystemExit(f"postgrasp calibrate failed: {r.stderr.strip()}")
    return load_mu(out), np.array(json.loads(js.read_text())["spread"]), time.perf_counter() - t0


def hand_calibrate(folder: Path, starts: int, walk: int, seed: int, probe_start: str) -> dict:
    out = folder / "hand-table.toml"
    with TwinProcess(folder, twin_hand(PLANNER), "--plant", "mujoco", "--seed", "0") as twin:
        t0 = time.perf_counter()
        r = cli("hand", "calibrate", "--config", twin.hand_path, "--starts", str(starts), "--walk", str(walk),
                "--seed", str(seed), "--probe-start", probe_start, "--quiet", "--out", str(out),
                "--log", str(folder / "calib.mcap"))
        secs = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"postgrasp hand calibrate failed ({r.returncode}): {r.stderr.strip()}")
    kept = re.search(r"# probes kept (\d+)/(\d+); rejected: (.*?); restored", r.stdout)
    hyst = re.search(r"max ([\d.]+)°", r.stdout)
    return {"table": out, "mu": load_mu(out), "seconds": secs, "kept": int(kept.group(1)), "probes": int(kept.group(2)),
            "rejected": kept.group(3), "hysteresis_max": float(hyst.group(1)) if hyst else float("nan")}


def run_target(folder: Path, table: Path, target, twin_seed: int) -> dict:
    hand = twin_hand(table)
    sub = folder / f"run-{target[0]:g}_{target[1]:g}-{twin_seed}"
    sub.mkdir()
    with TwinProcess(sub, hand, "--plant", "mujoco", "--seed", str(twin_seed)) as twin:
        t0 = time.perf_counter()
        r = cli("run", "--config", twin.hand_path, "--target", *(f"{v:g}" for v in target), "--quiet",
                "--log", str(sub / "run.mcap"))
        secs = time.perf_counter() - t0
    from postgrasp.io.mcap import read_log

    steps, err = None, float("nan")
    try:
        lg = read_log(sub / "run.mcap")
        obs = lg.observations
        if obs:
            steps = int(obs[-1]["k"])
            err = float(np.linalg.norm(np.array(obs[-1]["pose"]) - np.array(target)))
    except Exception:  # the summary line still says what happened
        pass
    line = next((ln for ln in r.stdout.splitlines() if ln.strip()), "")
    return {"target": list(target), "twin_seed": twin_seed, "success": r.returncode == 0 and "success" in r.stdout,
            "exit": r.returncode, "steps": steps, "final_error": err, "seconds": secs, "summary": line.strip()}


def markdown(names, axes, hand, off, floor, spread) -> str:
    rows = ["| action | axis | hand | offline | \\|hand − offline\\| | offline spread | floor: \\|offline − offline(seed+1)\\| |",
            "|---|---|---|---|---|---|---|"]
    for a in range(1, len(names)):
        for d, ax in enumerate(axes):
            rows.append(f"| {names[a]} | {ax} | {hand[a, d]:+.3f} | {off[a, d]:+.3f} | {abs(hand[a, d] - off[a, d]):.3f} "
                        f"| {spread[a, d]:.3f} | {abs(floor[a, d]):.3f} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--starts", type=int, default=20, help="start states of both calibrations (default 20)")
    ap.add_argument("--walk", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0, help="calibration seed (default 0); the floor uses seed + 1")
    ap.add_argument("--probe-start", choices=("walk", "restore"), default="walk", help="hand calibrate's mode")
    ap.add_argument("--twin-seeds", type=int, default=3, help="runs per target, twin seeds 1..T (default 3)")
    ap.add_argument("--json", metavar="FILE", help="write the results")
    args = ap.parse_args(argv)
    for flag, value, lo in (("--starts", args.starts, 1), ("--walk", args.walk, 0), ("--seed", args.seed, 0),
                            ("--twin-seeds", args.twin_seeds, 0)):
        if value < lo:
            print(f"bench_twin: {flag} = {value}: must be >= {lo}", file=sys.stderr)
            return 2
    from postgrasp.io.config import load_config

    cfg = load_config(PLANNER)
    names, axes = cfg.actions.names, cfg.effects.axes
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-twin-") as tmp:
        folder = Path(tmp)
        hand = hand_calibrate(folder, args.starts, args.walk, args.seed, args.probe_start)
        off, spread, off_s = offline(folder, args.starts, args.walk, args.seed)
        off2, _, _ = offline(folder, args.starts, args.walk, args.seed + 1)
        diff, floor = np.abs(hand["mu"] - off)[1:], np.abs(off2 - off)[1:]  # the null action is 0 by construction
        runs = [run_target(folder, hand["table"], t, s) for t in TARGETS for s in range(1, args.twin_seeds + 1)]
    total = time.perf_counter() - t_all
    ok = sum(r["success"] for r in runs)
    print(f"# MuJoCo twin (v2 hand, {PLANNER.name}, noise 0.1°): hand calibrate --starts {args.starts} --walk "
          f"{args.walk} --seed {args.seed} --probe-start {args.probe_start} through the emulated servos, "
          f"{hand['kept']}/{hand['probes']} probes kept (rejected: {hand['rejected']}), {hand['seconds']:.0f} s; "
          f"largest hysteresis {hand['hysteresis_max']:.3f}°; offline calibrate {off_s:.1f} s\n")
    print(markdown(names, axes, hand["mu"], off, off2 - off, spread))
    print(f"\n# |hand − offline|: median {np.median(diff):.3f}°, max {diff.max():.3f}°; noise floor "
          f"|offline(seed {args.seed}) − offline(seed {args.seed + 1})|: median {np.median(floor):.3f}°, "
          f"max {floor.max():.3f}°\n")
    print("| target | twin seed | outcome | steps | final error (°) |\n|---|---|---|---|---|")
    for r in runs:
        out = "converged" if r["success"] else f"not converged (exit {r['exit']})"
        steps = "—" if r["steps"] is None else r["steps"]
        print(f"| [{r['target'][0]:g}, {r['target'][1]:g}] | {r['twin_seed']} | {out} | {steps} | {r['final_error']:.2f} |")
    if runs:
        print(f"\n# run with the hand-calibrated table: {ok}/{len(runs)} converged ({100 * ok / len(runs):.0f} %); "
              f"bar >= 90 %; total {total:.0f} s")
    if args.json:
        doc = {"starts": args.starts, "walk": args.walk, "seed": args.seed, "probe_start": args.probe_start,
               "names": list(names), "axes": list(axes), "hand": hand["mu"].tolist(), "offline": off.tolist(),
               "offline_other_seed": off2.tolist(), "offline_spread": spread.tolist(),
               "difference": {"median": float(np.median(diff)), "max": float(diff.max())},
               "floor": {"median": float(np.median(floor)), "max": float(floor.max())},
               "hand_calibrate": {k: v for k, v in hand.items() if k not in ("mu", "table")},
               "runs": runs, "converged": ok, "seconds": total,
               "machine": {"python": platform.python_version(), "cpus": __import__("os").cpu_count()}}
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
