"""A delayed pose stream on the twin: does the loop plan on poses measured before the last motion settled?

The table twin (emulated servos on a pseudo-terminal, the real dynamixel-sdk, the paper's table plant,
its pose on real UDP) streams every 10 ms, each datagram stamped when measured and sent ``--delay-ms``
later (``postgrasp.twin.Twin(delay_s=...)``).  ``postgrasp.hardware.runtime.Runtime`` runs one episode
to the target; the script prints the plant's largest true tilt during the episode (an overshoot past
the target is a step planned on a pose from before the previous motion), the steps, and the stop.

    PYTHONPATH=src python examples/delayed_pose_stream.py [--delay-ms 150] [--target 15] [--runs 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import tomllib

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def one_run(preset: str, target: list[float], delay_s: float, seed: int) -> dict:
    """One episode on a fresh twin; the largest true tilt, the steps, the stop reason."""
    from postgrasp.hardware.config import hand_config_from_dict
    from postgrasp.hardware.emulator import ServoEmulator, start_positions
    from postgrasp.hardware.runtime import Runtime, make_io
    from postgrasp.plants import TablePlant
    from postgrasp.twin import Twin

    with open(os.path.join(ROOT, "examples", "hand-emulated.toml"), "rb") as fh:
        data = tomllib.load(fh)
    udp = free_udp_port()
    data["planner"] = {"preset": preset}
    data["pose_source"]["port"] = udp
    data["runtime"]["target"] = target
    data["motors"]["port"] = "/dev/null"
    hand = hand_config_from_dict(data)
    emu = ServoEmulator([s.id for s in hand.servos], start_positions(hand)).start()
    data["motors"]["port"] = emu.port
    data["motors"]["latency_timer_ms"] = 8.0
    hand = hand_config_from_dict(data)
    twin = Twin(hand, emu, TablePlant(hand.planner, seed=seed), udp, delay_s=delay_s).start()
    true_tilt: list[float] = []
    step_ms: list[float] = []

    def on_step(rec):
        true_tilt.append(float(twin.follower.pose[0]))
        step_ms.append(float(rec.timings.get("step", np.nan)))

    try:
        backend, source, _ = make_io(hand)
        rt = Runtime(hand, backend, source, target=target, signals=False, on_step=on_step)
        res = rt.run()
        true_tilt.append(float(twin.follower.pose[0]))
    finally:
        twin.stop()
        emu.stop()
    return {"max_tilt": max(true_tilt), "final_tilt": true_tilt[-1], "steps": res.steps, "reason": res.reason,
            "step_ms": float(np.nanmedian(step_ms[1:])) if len(step_ms) > 1 else float("nan")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delay-ms", type=float, default=150.0, help="stream latency (default 150)")
    ap.add_argument("--target", type=float, nargs="+", default=[15.0], help="target pose (default 15: a tilt)")
    ap.add_argument("--preset", default="paper-tilt", help="planner preset (default paper-tilt)")
    ap.add_argument("--runs", type=int, default=3, help="episodes, plant seeds 0.. (default 3)")
    args = ap.parse_args()
    import postgrasp

    print(f"# postgrasp from {os.path.dirname(postgrasp.__file__)}; delay {args.delay_ms:g} ms, target "
          f"{args.target}, preset {args.preset}", flush=True)
    rows = []
    for seed in range(args.runs):
        r = one_run(args.preset, args.target, args.delay_ms / 1000.0, seed)
        rows.append(r)
        print(f"seed {seed}: max tilt {r['max_tilt']:.2f}°, final {r['final_tilt']:.2f}°, {r['steps']} steps "
              f"(median {r['step_ms']:.0f} ms), {r['reason']}", flush=True)
    mx = [r["max_tilt"] for r in rows]
    st = [r["steps"] for r in rows]
    print(f"max tilt median {np.median(mx):.2f}° (worst {max(mx):.2f}°), steps median {np.median(st):g} "
          f"(range {min(st)}-{max(st)})")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
