"""The live view's cost to the loop, in one run: per-step loop time with and without Foxglove viewers.

The same simulated episodes (paper 2-D preset, table plant, every paper target,
the same seeds) run, interleaved round by round, under four set-ups:

- ``baseline``: no live view (the step record goes nowhere);
- ``server``: a :class:`~postgrasp.io.live.LiveView` running, no client;
- ``client``: one WebSocket client (another process) subscribed to every channel, reading;
- ``stalled``: one client subscribed to every channel that never reads (its queue fills, the SDK drops).

Also reported: the time spent inside :meth:`LiveView.publish` per step (what
the loop itself pays; the rest of a difference is the SDK's server threads
and the viewer process competing for the cores).

Every set-up records each step through :class:`~postgrasp.io.mcap.EpisodeLogger`
(without a file, so only the live view differs).  The per-step time is the
loop's own (``run_episode``'s ``on_step`` to ``on_step``: plan, plant,
record); reported: median per step and the ratio to ``baseline`` in the
same run (1.0 = no cost).

    nice python benchmarks/bench_live.py --rounds 7
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "src"))

import postgrasp as pg  # noqa: E402
from postgrasp.io.live import LiveView  # noqa: E402
from postgrasp.io.mcap import EpisodeLogger  # noqa: E402
from postgrasp.presets import TWO_DIM_TARGETS  # noqa: E402

CLIENT = r"""
import json, sys, time
from websockets.sync.client import connect
port, read = int(sys.argv[1]), sys.argv[2] == "read"
with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"],
             ping_interval=None) as ws:
    chans = {}
    while len(chans) < 10:
        m = ws.recv()
        if isinstance(m, str) and json.loads(m).get("op") == "advertise":
            for c in json.loads(m)["channels"]:
                chans[c["id"]] = c
    ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": i, "channelId": c} for i, c in enumerate(chans)]}))
    print("subscribed", flush=True)
    n = 0
    while True:
        if read:
            try:
                ws.recv(timeout=30)
                n += 1
            except Exception:
                break
        else:
            time.sleep(3600)
"""


def episodes(cfg, live, seeds) -> list[float]:
    """Per-step loop times (s) of the episodes to every paper target for ``seeds``."""
    planner = pg.Planner(cfg)
    plant = pg.TablePlant(cfg)
    out: list[float] = []
    for seed in seeds:
        for target in TWO_DIM_TARGETS:
            logger = EpisodeLogger(None, cfg, target, source="simulate", live=live)
            last = [time.perf_counter()]

            def on_step(k, plan, obs, last=last, logger=logger):
                logger.on_step(k, plan, obs)
                now = time.perf_counter()
                out.append(now - last[0])
                last[0] = now

            ep = pg.run_episode(planner, plant, target, seed=seed, on_step=on_step)
            logger.finish_episode(ep)
    return out


def client(port: int, read: bool) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", CLIENT, str(port), "read" if read else "stall"],
                         stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "subscribed"
    time.sleep(0.3)
    return p


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--seeds", type=int, default=6, help="seeds per round (x 5 targets)")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    cfg = pg.paper_config("2d")
    views = {name: LiveView("127.0.0.1", 0, axes=cfg.effects.axes) for name in ("server", "client", "stalled")}
    clients = [client(views["client"].port, True), client(views["stalled"].port, False)]
    times: dict[str, list[float]] = {n: [] for n in ("baseline", "server", "client", "stalled")}
    publish: dict[str, list[float]] = {n: [] for n in times}
    try:
        episodes(cfg, None, range(2))  # warm-up
        for r in range(args.rounds):
            seeds = range(r * args.seeds, (r + 1) * args.seeds)
            names = list(times)
            for name in names[r % 4:] + names[:r % 4]:  # rotate the order: no set-up always runs first
                view = views.get(name)
                before = 0 if view is None else view.publish_ns
                steps = episodes(cfg, view, seeds)
                times[name] += [statistics.median(steps)]
                if view is not None:
                    publish[name] += [(view.publish_ns - before) / len(steps) / 1e3]
    finally:
        for c in clients:
            c.kill()
            c.wait()
        for v in views.values():
            v.close()
    base = statistics.median(times["baseline"])
    rows = {n: {"median_step_us": statistics.median(t) * 1e6, "ratio": statistics.median(t) / base,
                "publish_us": statistics.median(publish[n]) if publish[n] else 0.0,
                "rounds": [x * 1e6 for x in t]} for n, t in times.items()}
    print(f"per-step loop time, median of {args.rounds} rounds x {args.seeds * len(TWO_DIM_TARGETS)} episodes")
    print("| set-up | median per step (µs) | ratio to baseline | in LiveView.publish per step (µs) |")
    print("|---|---|---|---|")
    for n, row in rows.items():
        print(f"| {n} | {row['median_step_us']:.1f} | {row['ratio']:.3f} | {row['publish_us']:.1f} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    np.seterr(all="raise")
    sys.exit(main())
