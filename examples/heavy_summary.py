"""Summarise `postgrasp reach --out` results files: trials, converged, slips, other failures, mean steps
of the converged trials and the smallest grasp margin seen, one row per file (the heavy-object study of
docs/mujoco.md).  Usage: python examples/heavy_summary.py docs/mujoco/heavy-v2-*.json"""
import json
import sys
from collections import Counter

print("| results | trials | converged | slips | other failures | mean steps (converged) | min margin |")
print("|---|---|---|---|---|---|---|")
for path in sys.argv[1:]:
    with open(path) as f:
        records = json.load(f)["records"]
    outcomes = Counter(r["outcome"] for r in records)
    ok = [r["steps"] for r in records if r["success"]]
    margins = [r["min_margin"] for r in records if r.get("min_margin") is not None]
    other = len(records) - outcomes["success"] - outcomes["slip"]
    steps = f"{sum(ok) / len(ok):.1f}" if ok else "—"
    gmin = f"{min(margins):.2f}" if margins else "—"
    print(f"| {path} | {len(records)} | {outcomes['success']} | {outcomes['slip']} | {other} | {steps} | {gmin} |")
