"""Wall time of `postgrasp reproduce --repeats R` per executor and worker count, measured in one run.

    python benchmarks/bench_executors.py                # R = 20: local x1 (baseline), local x2, ray x2
    python benchmarks/bench_executors.py --repeats 5 --no-ray

Each configuration runs in a fresh process (as a user would run it) into its own folder; the
script checks that every results.json holds the same numbers and reports the ratio of each wall
time to the one-worker baseline (median of --runs runs).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--no-ray", action="store_true")
    args = ap.parse_args(argv)
    configs = [("local", 1), ("local", 2)] + ([] if args.no_ray else [("ray", 2)])
    times: dict = {c: [] for c in configs}
    docs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for run in range(args.runs):
            for ex, w in configs:
                out = Path(tmp) / f"{ex}{w}-{run}"
                cmd = [sys.executable, "-m", "postgrasp", "reproduce", "--repeats", str(args.repeats), "--quiet",
                       "--out", str(out), "--workers", str(w), "--executor", ex]
                t0 = time.perf_counter()
                subprocess.run(cmd, check=True, capture_output=True)
                times[(ex, w)].append(time.perf_counter() - t0)
                docs[(ex, w)] = json.loads((out / "results.json").read_text())
    same = all(d == docs[configs[0]] for d in docs.values())
    base = float(np.median(times[configs[0]]))
    print(f"# postgrasp reproduce --repeats {args.repeats}: wall time per executor (median of {args.runs}), "
          f"identical results.json: {same}\n")
    print("| executor | workers | median wall time (s) | vs local x1 |")
    print("|---|---|---|---|")
    for ex, w in configs:
        med = float(np.median(times[(ex, w)]))
        print(f"| {ex} | {w} | {med:.2f} | {med / base:.2f}× |")
    if not same:
        sys.exit(1)


if __name__ == "__main__":
    main()
