"""Decision latency and reproduce wall time of this tree against a previous git revision, in one run.

    python benchmarks/compare.py --baseline-ref main
    python benchmarks/compare.py --baseline-ref HEAD~3 --horizons 1 3 6 --rounds 6 --reproduce-runs 5

The baseline revision's ``src/`` is exported with ``git archive`` into a temporary folder.  Each
side runs in one long-lived worker subprocess (``PYTHONPATH`` = that side's ``src/``) that times
``Planner.plan`` on the same states: closed-loop states of the paper's 2-D task, drawn once by the
current tree (``--random-states``: uniformly drawn hard states).  Both workers are pinned to one
CPU and the sides alternate block by block (A B, then B A, ...) so that both see the same machine load; per state the best time over all
rounds and repeats is kept, and the table shows p50 and p99 over the states and the ratios
current / baseline (below 1 = faster).

The reproduce row times ``python -m postgrasp reproduce`` (process start included), alternating
sides, and reports the ratio of the medians; it also says whether both sides wrote the same
results.json bytes.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent


# ----------------------------------------------------------------------------- worker side


def worker() -> None:
    """Answer JSON-line commands on stdin: ``states``, ``time``, ``quit``."""
    import numpy as np

    import postgrasp as pg

    planners: dict = {}
    states: list = []
    for line in sys.stdin:
        cmd = json.loads(line)
        if cmd["cmd"] == "quit":
            return
        if cmd["cmd"] == "states":
            sys.path.insert(0, str(HERE))
            import bench_planner

            make = bench_planner.random_states if cmd["random"] else bench_planner.episode_states
            out = [[p.tolist(), m.tolist(), t.tolist(), prev] for p, m, t, prev in make(cmd["n"], cmd["seed"])]
            reply = out
        elif cmd["cmd"] == "load":
            states = [(np.array(p), np.array(m), np.array(t), prev) for p, m, t, prev in cmd["states"]]
            reply = len(states)
        else:  # time
            key = (cmd["H"], cmd["method"])
            if key not in planners:
                planners[key] = pg.Planner(pg.paper_config("2d", horizon=cmd["H"]), search=cmd["method"])
                for st in states[:3]:
                    _plan(planners[key], st, pg)
            planner = planners[key]
            reply = []
            for st in states:
                best = None
                for _ in range(cmd["repeat"]):
                    t0 = time.perf_counter()
                    if not _plan(planner, st, pg):
                        break
                    dt = time.perf_counter() - t0
                    best = dt if best is None else min(best, dt)
                reply.append(best)
        sys.stdout.write(json.dumps(reply) + "\n")
        sys.stdout.flush()


def _plan(planner, st, pg) -> bool:
    """One decision; False when the search refuses the state (frontier limit) or nothing is feasible."""
    try:
        planner.plan(*st)
    except (pg.SearchError, pg.InfeasibleError):
        return False
    return True


# ----------------------------------------------------------------------------- driver side


class Side:
    """One tree (its ``src`` folder) behind a worker subprocess."""

    def __init__(self, label: str, src: Path, cpu: int | None = None):
        self.label, self.src = label, src
        self.env = dict(os.environ, PYTHONPATH=str(src))
        self.proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--worker"], env=self.env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        if cpu is not None and hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(self.proc.pid, {cpu})  # both sides on one core: the same contention

    def ask(self, **cmd):
        self.proc.stdin.write(json.dumps(cmd) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise SystemExit(f"compare: the {self.label} worker died (src = {self.src})")
        return json.loads(line)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.write(json.dumps({"cmd": "quit"}) + "\n")
            self.proc.stdin.flush()
            self.proc.wait(timeout=30)


def export_revision(ref: str, dest: Path) -> Path:
    """``git archive`` the ``src`` folder of ``ref`` into ``dest``; returns ``dest/src``."""
    try:
        data = subprocess.run(["git", "-C", str(REPO), "archive", "--format=tar", ref, "src"],
                              check=True, capture_output=True).stdout
    except subprocess.CalledProcessError as exc:
        raise SystemExit(f"compare: --baseline-ref {ref!r}: {exc.stderr.decode().strip()}") from None
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(dest, filter="data")
    return dest / "src"


def percentile(values: list[float], q: float) -> float:
    import numpy as np

    return float(np.percentile(values, q))


def time_reproduce(sides: list[Side], runs: int, tmp: Path) -> dict:
    walls: dict[str, list[float]] = {s.label: [] for s in sides}
    for i in range(runs):
        for s in sides if i % 2 == 0 else sides[::-1]:
            out = tmp / f"reproduce-{s.label}-{i}"
            t0 = time.perf_counter()
            done = subprocess.run([sys.executable, "-m", "postgrasp", "reproduce", "--out", str(out)], env=s.env,
                                  cwd=tmp, capture_output=True, text=True)
            walls[s.label].append(time.perf_counter() - t0)
            if done.returncode:
                raise SystemExit(f"compare: reproduce failed on the {s.label} side: {done.stderr.strip()}")
    def results(label):  # the results, without the provenance (its command names the side's --out folder)
        data = json.loads((tmp / f"reproduce-{label}-0" / "results.json").read_text())
        data.pop("provenance", None)
        return data

    same = results("baseline") == results("current")
    med = {k: statistics.median(v) for k, v in walls.items()}
    return dict(baseline_s=med["baseline"], current_s=med["current"], ratio=med["current"] / med["baseline"],
                runs=runs, identical_results=same)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline-ref", required=True, metavar="REV", help="git revision to compare against")
    ap.add_argument("--horizons", type=int, nargs="+", default=[1, 2, 3, 4, 5, 6])
    ap.add_argument("--method", default="auto", help="search method (default auto)")
    ap.add_argument("--states", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=4, help="alternating timing rounds per side")
    ap.add_argument("--repeat", type=int, default=3, help="calls per state per round (best kept)")
    ap.add_argument("--random-states", action="store_true", help="uniformly drawn hard states")
    ap.add_argument("--reproduce-runs", type=int, default=3, help="reproduce runs per side (0: skip)")
    ap.add_argument("--cpu", type=int, default=None,
                    help="pin both workers to this CPU (default: the last one allowed; -1: no pinning)")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    cpu = args.cpu
    if cpu is None and hasattr(os, "sched_getaffinity"):
        cpu = max(os.sched_getaffinity(0))
    cpu = None if cpu is not None and cpu < 0 else cpu

    with tempfile.TemporaryDirectory(prefix="postgrasp-compare-") as tmpdir:
        tmp = Path(tmpdir)
        sides = [Side("baseline", export_revision(args.baseline_ref, tmp / "baseline"), cpu),
                 Side("current", REPO / "src", cpu)]
        try:
            states = sides[1].ask(cmd="states", n=args.states, seed=0, random=args.random_states)
            for s in sides:
                s.ask(cmd="load", states=states)
            rows = []
            for H in args.horizons:
                best: dict[str, list] = {s.label: [None] * len(states) for s in sides}
                for r in range(args.rounds):
                    for s in sides if r % 2 == 0 else sides[::-1]:
                        got = s.ask(cmd="time", H=H, method=args.method, repeat=args.repeat)
                        best[s.label] = [g if b is None else (b if g is None else min(b, g))
                                         for b, g in zip(best[s.label], got)]
                both = [i for i in range(len(states)) if best["baseline"][i] is not None and best["current"][i] is not None]
                row = dict(H=H, states=len(both))
                for label in ("baseline", "current"):
                    t = [best[label][i] * 1e6 for i in both]
                    row[f"{label}_p50_us"], row[f"{label}_p99_us"] = percentile(t, 50), percentile(t, 99)
                row["p50_ratio"] = row["current_p50_us"] / row["baseline_p50_us"]
                row["p99_ratio"] = row["current_p99_us"] / row["baseline_p99_us"]
                rows.append(row)
                sys.stderr.write(f"H = {H}: p50 ratio {row['p50_ratio']:.3f}, p99 ratio {row['p99_ratio']:.3f}\n")
        finally:
            for s in sides:
                s.close()
        repro = time_reproduce(sides, args.reproduce_runs, tmp) if args.reproduce_runs > 0 else None

    kind = "uniformly drawn hard states" if args.random_states else "closed-loop states"
    print(f"# current tree vs {args.baseline_ref}: Planner.plan latency, paper 2-D task, search {args.method}, "
          f"{kind}, best of {args.rounds} rounds x {args.repeat} per state\n")
    print("| H | baseline p50 (µs) | current p50 (µs) | p50 ratio | baseline p99 (µs) | current p99 (µs) "
          "| p99 ratio | states |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['H']} | {r['baseline_p50_us']:.1f} | {r['current_p50_us']:.1f} | {r['p50_ratio']:.3f} "
              f"| {r['baseline_p99_us']:.1f} | {r['current_p99_us']:.1f} | {r['p99_ratio']:.3f} | {r['states']} |")
    if repro:
        print(f"\n`postgrasp reproduce` wall time (median of {repro['runs']} each): baseline "
              f"{repro['baseline_s']:.2f} s, current {repro['current_s']:.2f} s, ratio {repro['ratio']:.3f}; "
              f"results.json identical: {'yes' if repro['identical_results'] else 'NO'}")
    if args.json:
        Path(args.json).write_text(json.dumps(dict(latency=rows, reproduce=repro), indent=2) + "\n")


if __name__ == "__main__":
    if sys.argv[1:2] == ["--worker"]:
        worker()
    else:
        main()
