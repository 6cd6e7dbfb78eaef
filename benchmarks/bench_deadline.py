"""Decision latency against the decision deadline, in the hardware runtime's closed loop.

The runtime (:class:`postgrasp.hardware.runtime.Runtime`) drives the table plant
(``backend = "plant"``, the plant pose source: no bus, no sockets; or with
``--twin`` the servo emulator and the pose stream of ``postgrasp twin`` in its
own process, over a pty and UDP, as ``postgrasp run`` on the twin) on the
paper's 2-D task with horizon H and ``safety.decision_deadline_ms``; every
decision's latency (from the loop's call of the policy to its answer) is
recorded with what became of it: executed on time (the search finished, or
stopped at the deadline with its incumbent), or refused (``deadline_miss``:
not executed, the state observed again).  Reported: median, p99 and max of
the latency as ratios to the deadline, for all decisions and for the executed
ones, and the counts; the CPU time of the deciding thread shows how much of the
latency was computing (the rest: the process waiting for a core).  ``--states N``: the planner alone
on hard states (where its search meets the deadline), with the runtime's admission rule.

    nice python benchmarks/bench_deadline.py                      # H = 8, 5 ms, 5 targets x 4 seeds
    nice python benchmarks/bench_deadline.py --twin --repeats 1           # on the twin
    nice python benchmarks/bench_deadline.py --states 300                 # the planner alone, hard states
    nice python benchmarks/bench_deadline.py --twin --period 100 --repeats 1  # step durations, wait = "period"
    nice python benchmarks/bench_deadline.py --horizon 8 --deadline-ms 5 --repeats 4 --json deadline.json
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from servo_emulator import TwinProcess, example_hand_dict, free_udp_port

from postgrasp.errors import PostgraspError
from postgrasp.hardware import runtime as _runtime
from postgrasp.hardware.config import hand_config_from_dict, load_hand_config
from postgrasp.hardware.runtime import Runtime, make_io
from postgrasp.loop import PlannerPolicy
from postgrasp.planner import Planner
from postgrasp.presets import TWO_DIM_TARGETS


class TimedPolicy(PlannerPolicy):
    """The runtime's policy, also recording each decision's CPU time (ms) of this thread."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.cpu: list[float] = []

    def decide(self, tracks):
        c0 = time.thread_time()
        out = super().decide(tracks)
        self.cpu.append((time.thread_time() - c0) * 1000)
        return out


PRESET = "paper-2d"
#: The runtime's admission tolerance (ms) in this tree (None before it existed: a found plan was executed).
TOLERANCE = getattr(_runtime, "DEADLINE_TOLERANCE_MS", None)
sys.path.insert(0, str(ROOT / "benchmarks"))


def hand_dict(horizon: int, deadline_ms: float, max_steps: int, udp: int, period_ms: float | None = None) -> dict:
    data = example_hand_dict("/dev/null", udp)
    data["planner"].update(horizon=horizon, preset=PRESET)
    data["safety"].update(decision_deadline_ms=deadline_ms, max_deadline_misses=50)
    data["runtime"].update(max_steps=max_steps)
    if period_ms is not None:
        data["runtime"].update(wait="period", period_ms=period_ms)
    return data


def run(horizon: int, deadline_ms: float, repeats: int, max_steps: int, twin=None) -> dict:
    lat, cpus, executed, optimal, steps, starts = [], [], [], [], [], []
    for r in range(repeats):
        for i, target in enumerate(TWO_DIM_TARGETS):
            if twin is not None:
                hand = load_hand_config(twin.hand_path)
            else:
                data = hand_dict(horizon, deadline_ms, max_steps, 0)
                data["motors"] = {"backend": "plant"}
                data["pose_source"] = {"kind": "plant"}
                data["runtime"].update(seed=1000 * r + i)
                hand = hand_config_from_dict(data)
            backend, source, _ = make_io(hand)
            policy = TimedPolicy(Planner(hand.planner), margins=False, deadline_ms=deadline_ms)

            def seen(step, cpu=policy.cpu):
                if math.isnan(step.latency):
                    return  # the last observation: no decision
                lat.append(step.latency * 1000)
                cpus.append(cpu[-1])
                executed.append(step.executed)
                optimal.append(step.plan is not None and step.plan.optimal)
                if step.executed and step.k > 0:  # step 0 counts from the start-up
                    steps.append(step.timings["step"])

            rt = Runtime(hand, backend, source, target=target, signals=False, policy=policy, on_step=seen)
            rt.run()
            schedule = getattr(rt.link, "schedule", None)  # this tree's step starts (wait = "period")
            if schedule is not None:
                starts.extend(np.diff(schedule.starts) * 1000)
    return {"lat": lat, "cpus": cpus, "executed": executed, "optimal": optimal, "steps": steps, "starts": starts}


def summary(raw: dict, horizon: int, deadline_ms: float) -> dict:
    lat_a, ex = np.array(raw["lat"]), np.array(raw["executed"], dtype=bool)

    def stats(x):
        x = x / deadline_ms
        if not x.size:
            return {"n": 0}
        return {"n": int(x.size), "p50": float(np.median(x)), "p99": float(np.percentile(x, 99)), "max": float(x.max())}

    return {"horizon": horizon, "deadline_ms": deadline_ms, "tolerance_ms": TOLERANCE, "decisions": len(lat_a),
                "executed": int(ex.sum()), "refused": int((~ex).sum()), "finished": int(np.sum(raw["optimal"])),
                "all": stats(lat_a), "executed_ratio": stats(lat_a[ex]), "cpu": stats(np.array(raw["cpus"])),
                "steps_ms": stats(np.array(raw.get("steps", [])) * deadline_ms),
        "starts_ms": stats(np.array(raw.get("starts", [])) * deadline_ms),
        "load": os.getloadavg()[0], "gc_threshold": gc.get_threshold(), "python": platform.python_version()}


def hard_states(horizon: int, deadline_ms: float, n: int) -> dict:
    """The planner alone on hard states (``bench_planner.random_states``): where the search meets the deadline."""
    from bench_planner import random_states

    planner = Planner(hand_config_from_dict(hand_dict(horizon, deadline_ms, 40, 0)).planner)
    lat, cpus, executed, optimal = [], [], [], []
    for st in random_states(n):
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            plan = planner.plan(*st, deadline_ms=deadline_ms)
        except PostgraspError:  # no feasible sequence in time (or none at all): a miss
            plan = None
        ms = (time.perf_counter() - t0) * 1000
        lat.append(ms)
        cpus.append((time.thread_time() - c0) * 1000)
        optimal.append(plan is not None and plan.optimal)
        executed.append(plan is not None and (TOLERANCE is None or ms <= deadline_ms + TOLERANCE))
    return {"lat": lat, "cpus": cpus, "executed": executed, "optimal": optimal}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon", type=int, default=8)
    ap.add_argument("--deadline-ms", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--max-steps", type=int, default=40)
    ap.add_argument("--twin", action="store_true",
                    help="drive `postgrasp twin` in its own process (servo emulator on a pty, poses over UDP)")
    ap.add_argument("--states", type=int, metavar="N",
                    help="instead: the planner alone on N hard states (a target within 0.5-10 degrees)")
    ap.add_argument("--period", type=float, metavar="MS",
                    help='with --twin: runtime.wait = "period" with this period_ms; reports the step durations')
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    if args.twin:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            twin = TwinProcess(tmp, hand_dict(args.horizon, args.deadline_ms, args.max_steps, free_udp_port(),
                                              args.period))
            try:
                raw = run(args.horizon, args.deadline_ms, args.repeats, args.max_steps, twin)
            finally:
                twin.stop()
        setup = "twin"
    elif args.states:
        raw, setup = hard_states(args.horizon, args.deadline_ms, args.states), f"planner, {args.states} hard states"
    else:
        raw, setup = run(args.horizon, args.deadline_ms, args.repeats, args.max_steps), "plant"
    row = {"setup": setup, **summary(raw, args.horizon, args.deadline_ms)}
    print(f"{row['setup']}: H = {row['horizon']}, deadline {row['deadline_ms']:g} ms: {row['decisions']} decisions, "
          f"{row['finished']} finished searches, {row['executed']} executed, {row['refused']} refused (deadline_miss, "
          f"tolerance {row['tolerance_ms']} ms)")
    names = {"all": "latency, all decisions", "executed_ratio": "latency, executed", "cpu": "CPU time, all"}
    for name, what in names.items():
        s = row[name]
        if s["n"]:
            print(f"  {what} / deadline (n = {s['n']}): "
                  f"median {s['p50']:.3f}, p99 {s['p99']:.3f}, max {s['max']:.3f}")
    what = {"steps_ms": "step durations (log timing 'step', record to record)",
            "starts_ms": "intervals between step starts (the schedule's)"}
    for name, text in what.items():
        st = row[name]
        if args.period and st["n"]:
            print(f"  {text}, period_ms = {args.period:g} (n = {st['n']}): "
                  f"median {st['p50']:.2f} ms, p99 {st['p99']:.2f} ms, max {st['max']:.2f} ms")
    print(f"  load average {row['load']:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(row, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
