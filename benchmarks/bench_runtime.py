"""Per-step overhead of the real-time loop beyond planning, with the servo emulator, measured in one run.

The loop runs the paper's 2-D task (all five targets, R repeats each) in three
set-ups, all in this process:

- ``plant``: ``backend = "plant"`` with the plant pose source, the baseline:
  the loop's own bookkeeping, no bus, no sockets;
- ``emulator``: the real dynamixel-sdk over a pseudo-terminal to
  tests/servo_emulator.py (one GroupSyncWrite + GroupSyncRead per step, goals
  verified), poses over UDP on 127.0.0.1, no log;
- ``emulator+mcap``: the same, writing the MCAP log flushed every step;
- ``process``, ``process+mcap``: the emulator and the pose stream in their own
  process (``tests/servo_emulator.py --hand``), as a real bus and tracker
  would be: the loop's process no longer shares its interpreter lock with them.

Overhead per step = step time − planning − idle waiting (settle polling sleeps
and waiting for the next pose datagram): what the loop itself costs.  The
emulator servos settle instantly, so no step waits for motion.  Reports
median and p99 of the overhead and of its parts, and the ratio to the baseline.

    nice python benchmarks/bench_runtime.py                    # 5 targets x 4 repeats per set-up
    nice python benchmarks/bench_runtime.py --repeats 10 --json runtime.json
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from servo_emulator import (  # noqa: E402
    Rig,
    ServoEmulator,
    example_hand_dict,
    free_udp_port,
    start_positions,
    toml_dumps,
)

from postgrasp.hardware.config import hand_config_from_dict  # noqa: E402
from postgrasp.hardware.runtime import Runtime, make_io  # noqa: E402
from postgrasp.io.mcap import EpisodeLogger  # noqa: E402
from postgrasp.plants import TablePlant  # noqa: E402
from postgrasp.presets import TWO_DIM_TARGETS  # noqa: E402

PARTS = ("overhead", "read", "command", "log", "plan", "step")


def run_setup(name: str, repeats: int, tmp: Path) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {p: [] for p in PARTS}
    episodes = 0
    for r in range(repeats):
        for i, target in enumerate(TWO_DIM_TARGETS):
            seed = 1000 * r + i
            if name == "plant":
                data = example_hand_dict("/dev/null", 0)
                data["motors"] = {"backend": "plant"}
                data["pose_source"] = {"kind": "plant"}
                data["runtime"].update(seed=seed)
                hand = hand_config_from_dict(data)
                backend, source, _ = make_io(hand)
                rt = Runtime(hand, backend, source, target=target, signals=False)
                res = rt.run()
            elif name.startswith("process"):
                udp = free_udp_port()
                cfgfile = tmp / "hand.toml"
                cfgfile.write_text(toml_dumps(example_hand_dict("/dev/null", udp)))
                cmd = [sys.executable, str(ROOT / "tests" / "servo_emulator.py"), "--hand", str(cfgfile),
                       "--udp-port", str(udp), "--seed", str(seed), "--speed", "1e9", "--period", "0.001"]
                proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
                try:
                    port = proc.stdout.readline().strip()
                    hand = hand_config_from_dict(example_hand_dict(port, udp, runtime={"poll_ms": 1.0}))
                    backend, source, _ = make_io(hand)
                    rt = Runtime(hand, backend, source, target=target, signals=False)
                    if name.endswith("+mcap"):
                        rt.logger = EpisodeLogger(tmp / f"p{r}-{i}.mcap", hand.planner, rt.target, source="run")
                    res = rt.run()
                finally:
                    proc.stdin.close()
                    try:
                        proc.wait(timeout=5)
                    except subprocess.TimeoutExpired:
                        proc.kill()
            else:
                udp = free_udp_port()
                emu = ServoEmulator([1, 2, 3, 4, 5], speed_ticks_s=1e9)
                data = example_hand_dict(emu.port, udp, runtime={"poll_ms": 1.0})
                hand = hand_config_from_dict(data)
                for sid, t in start_positions(hand).items():
                    s = emu.servos[sid]
                    s._put(116, 4, t)
                    s.position = float(t)
                    s._sync_present()
                emu.start()
                rig = Rig(hand, emu, TablePlant(hand.planner, seed=seed), udp, period_s=0.001).start()
                try:
                    backend, source, _ = make_io(hand)
                    rt = Runtime(hand, backend, source, target=target, signals=False)
                    if name == "emulator+mcap":
                        rt.logger = EpisodeLogger(tmp / f"{r}-{i}.mcap", hand.planner, rt.target, source="run")
                    res = rt.run()
                finally:
                    rig.stop()
                    emu.stop()
            if res.reason != "success":
                raise SystemExit(f"{name}: episode {r}/{i} ended with {res.reason}: {res.message}")
            episodes += 1
            # Step 0 includes start-up (first pose); the last record has no decision.
            for rec in res.records[1:-1]:
                for p in PARTS:
                    out[p].append(rec.timings.get(p, 0.0))
    out["episodes"] = [episodes]
    return out


def stats(values) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)), "n": int(a.size)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=4, help="repeats of the five 2-D targets per set-up")
    ap.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    args = ap.parse_args()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("plant", "emulator", "emulator+mcap", "process", "process+mcap"):
            raw = run_setup(name, args.repeats, Path(tmp))
            results[name] = {p: stats(raw[p]) for p in PARTS}
            results[name]["episodes"] = raw["episodes"][0]
    base = results["plant"]["overhead"]["median"]
    print(f"# loop overhead per step beyond planning (ms); {platform.processor() or platform.machine()}, "
          f"Python {platform.python_version()}, {args.repeats} x 5 episodes per set-up")
    print(f"{'set-up':<15} {'steps':>6} {'overhead med':>13} {'p99':>8} {'read med':>9} {'command med':>12} "
          f"{'log med':>8} {'plan med':>9} {'x baseline':>11}")
    for name, r in results.items():
        print(f"{name:<15} {r['overhead']['n']:>6} {r['overhead']['median']:>13.3f} {r['overhead']['p99']:>8.3f} "
              f"{r['read']['median']:>9.3f} {r['command']['median']:>12.3f} {r['log']['median']:>8.3f} "
              f"{r['plan']['median']:>9.3f} {r['overhead']['median'] / base:>11.1f}")
    if args.json:
        Path(args.json).write_text(json.dumps({"repeats": args.repeats, "results": results,
                                               "python": platform.python_version(), "time": time.time()}, indent=2))


if __name__ == "__main__":
    main()
