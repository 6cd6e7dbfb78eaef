"""The closed loop against a baseline checkout, in one run: reproduce wall time and runtime overhead.

Runs, alternating baseline and this tree (each from its own ``src/`` on
``PYTHONPATH``, in fresh processes):

- ``postgrasp reproduce`` (optionally ``--repeats R --workers W``), wall time and
  CPU time (user + system, workers included: less sensitive to other load on
  the machine), medians of N, and checks that both ``results.json`` are
  byte-identical;
- ``benchmarks/bench_runtime.py --json`` of each tree (the loop's per-step
  overhead beyond planning, per set-up), medians over N runs.

Reports the ratio this tree / baseline (1.0 = no change; < 1 faster).

    git worktree add --detach /tmp/base <commit>        # the baseline, e.g. the branch point
    nice python benchmarks/bench_loop.py --base /tmp/base --n 5
    nice python benchmarks/bench_loop.py --base /tmp/base --n 5 --repeats 20 --workers 2 --skip-runtime
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _env(tree: Path) -> dict:
    return dict(os.environ, PYTHONPATH=str(tree / "src"))


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def reproduce(tree: Path, out: Path, extra: list[str]) -> tuple[float, float]:
    """Wall time and CPU time (user + system of the process and its workers), s."""
    t0, c0 = time.perf_counter(), _cpu()
    subprocess.run([sys.executable, "-m", "postgrasp", "reproduce", "--out", str(out), *extra], env=_env(tree),
                   cwd=out.parent, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0, _cpu() - c0


def runtime(tree: Path, out: Path, repeats: int, tries: int = 3) -> dict:
    """bench_runtime.py's results; a run whose emulated episode failed (a bus timeout on a loaded
    machine: the benchmark exits non-zero) is run again, up to ``tries`` times."""
    for attempt in range(tries):
        p = subprocess.run([sys.executable, str(tree / "benchmarks" / "bench_runtime.py"), "--repeats", str(repeats),
                            "--json", str(out)], env=_env(tree), cwd=tree, stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE, text=True)
        if p.returncode == 0:
            return json.loads(out.read_text())["results"]
        print(f"# {tree.name}: bench_runtime.py failed ({p.stderr.strip().splitlines()[-1]}); again", flush=True)
    raise SystemExit(f"bench_runtime.py of {tree} failed {tries} times")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, type=Path, help="root of the baseline checkout (a git worktree)")
    ap.add_argument("--n", type=int, default=5, help="runs per tree (medians)")
    ap.add_argument("--repeats", type=int, default=1, help="reproduce --repeats")
    ap.add_argument("--workers", type=int, default=None, help="reproduce --workers")
    ap.add_argument("--runtime-repeats", type=int, default=2, help="bench_runtime.py --repeats")
    ap.add_argument("--skip-runtime", action="store_true")
    args = ap.parse_args()
    trees = {"base": args.base.resolve(), "this": ROOT}
    extra = ["--repeats", str(args.repeats)] + ([] if args.workers is None else ["--workers", str(args.workers)])
    walls: dict[str, list[float]] = {k: [] for k in trees}
    cpus: dict[str, list[float]] = {k: [] for k in trees}
    over: dict[str, dict[str, list[float]]] = {k: {} for k in trees}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for i in range(args.n):
            for name, tree in trees.items():
                out = tmp / f"{name}-{i}"
                wall, cpu = reproduce(tree, out, extra)
                walls[name].append(wall)
                cpus[name].append(cpu)
            a, b = (tmp / f"{n}-{i}" / "results.json" for n in trees)
            if a.read_bytes() != b.read_bytes():
                raise SystemExit(f"results.json differ in run {i}")
            if not args.skip_runtime:
                for name, tree in trees.items():
                    res = runtime(tree, tmp / f"rt-{name}-{i}.json", args.runtime_repeats)
                    for setup, r in res.items():
                        over[name].setdefault(setup, []).append(r["overhead"]["median"])
    print(f"# reproduce {' '.join(extra)}: median of {args.n} (results.json identical in every run)")
    for what, data in (("wall", walls), ("cpu", cpus)):
        med = {k: statistics.median(v) for k, v in data.items()}
        print(f"{what:<5} base {med['base']:.3f} s   this {med['this']:.3f} s   ratio {med['this'] / med['base']:.3f}")
    if not args.skip_runtime:
        print(f"# runtime loop overhead per step beyond planning (ms), median over {args.n} runs of "
              f"bench_runtime.py --repeats {args.runtime_repeats}")
        print(f"{'set-up':<15} {'base':>8} {'this':>8} {'ratio':>7}")
        for setup in over["base"]:
            b, t = statistics.median(over["base"][setup]), statistics.median(over["this"][setup])
            print(f"{setup:<15} {b:>8.3f} {t:>8.3f} {t / b:>7.3f}")


if __name__ == "__main__":
    main()
