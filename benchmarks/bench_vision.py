"""Camera tracking on rendered frames of the MuJoCo twin: accuracy against the physics, frames per second
on one core, and camera calibration against the true intrinsics.

Frames: the tracking camera (640x480) at N random reachable states of the default hand (frame 0 the
reset grasp, pose zero), as ``postgrasp render --markers`` writes them.  Accuracy: |tracked -
physics| for tilt and rotation, median / p95 / max.  Speed: ``MarkerTracker.estimate`` per frame, one
thread pinned to one core; the baseline, measured in the same run on the same frames, is the tracker
without corner refinement (``refinement="none"``); ratios are medians.  Calibration: 15 rendered
ChArUco views, fx and fy against the camera's true focal length.

    python benchmarks/bench_vision.py                 # 200 states (the bar: median <= 0.1°, p95 <= 0.3°)
    python benchmarks/bench_vision.py --states 50 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=200)
    ap.add_argument("--views", type=int, default=15)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()

    from postgrasp.plants.mujoco.render import choose_gl

    choose_gl()
    import cv2

    from postgrasp.plants.mujoco.markers import BoardScene, MarkerScene, TrackingCamera, board_frames, marker_frames
    from postgrasp.plants.mujoco.plant import MujocoPlant
    from postgrasp.vision.camera import BoardSpec, calibrate_camera
    from postgrasp.vision.markers import DEFAULT_LAYOUT
    from postgrasp.vision.tracker import MarkerTracker

    cv2.setNumThreads(1)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    camera = TrackingCamera()
    plant = MujocoPlant(noise_sd=0.0)
    scene = MarkerScene(plant, DEFAULT_LAYOUT, camera)
    t0 = time.perf_counter()
    frames = list(marker_frames(scene, args.states, args.seed))
    render_s = time.perf_counter() - t0
    scene.close()
    truth = np.array([t for _, _, t in frames])
    intr = camera.intrinsics()
    rows = {}
    for method in ("apriltag", "subpix", "none"):
        tr = MarkerTracker(intr, DEFAULT_LAYOUT, refinement=method, max_jump_deg=90.0, max_reprojection_px=5.0)
        times, err = [], []
        for (name, img, _), t in zip(frames, truth):
            s = time.perf_counter()
            r = tr.estimate(img)
            times.append(time.perf_counter() - s)
            err.append(np.abs(r.pose - t) if r.ok else np.full(2, np.nan))
        err = np.array(err)
        ok = ~np.isnan(err[:, 0])
        e = err[ok]
        rows[method] = {
            "accepted": int(ok.sum()), "frames": len(frames), "rejected": dict(tr.rejected),
            "ms_median": 1000 * float(np.median(times)),
            "fps": 1.0 / float(np.median(times)),
            "tilt": [float(np.median(e[:, 0])), float(np.percentile(e[:, 0], 95)), float(e[:, 0].max())],
            "rotation": [float(np.median(e[:, 1])), float(np.percentile(e[:, 1], 95)), float(e[:, 1].max())],
        }
    base = rows["none"]["ms_median"]
    span = np.abs(truth).max(axis=0)
    print(f"# {len(frames)} rendered 640x480 frames at random reachable states (seed {args.seed}; |tilt| up to "
          f"{span[0]:.1f}°, |rotation| up to {span[1]:.1f}°), rendered in {render_s:.1f} s; {platform.processor() or platform.machine()}, one core")
    print("refinement  accepted  tilt med/p95/max (°)    rotation med/p95/max (°)  ms/frame  frames/s  x baseline")
    for method, r in rows.items():
        t, q = r["tilt"], r["rotation"]
        print(f"{method:10s}  {r['accepted']:4d}/{r['frames']:<4d} {t[0]:.3f} / {t[1]:.3f} / {t[2]:.3f}     "
              f"{q[0]:.3f} / {q[1]:.3f} / {q[2]:.3f}       {r['ms_median']:7.2f}  {r['fps']:8.1f}  {r['ms_median'] / base:10.2f}")
    board = BoardSpec.parse("charuco:7x5:0.03:0.022")
    bscene = BoardScene(board, camera)
    views = list(board_frames(bscene, args.views, args.seed))
    bscene.close()
    cal = calibrate_camera(views, board)
    f_true = intr.fx
    fx_err = 100 * (cal.intrinsics.fx / f_true - 1)
    fy_err = 100 * (cal.intrinsics.fy / f_true - 1)
    print(f"# camera calibration from {len(cal.used)} rendered views of {board}: fx {cal.intrinsics.fx:.2f} "
          f"({fx_err:+.3f} %), fy {cal.intrinsics.fy:.2f} ({fy_err:+.3f} %), true {f_true:.2f} px; "
          f"RMS {cal.rms:.3f} px; distortion {np.round(cal.intrinsics.dist, 4).tolist()}")
    a = rows["apriltag"]
    bar = (a["accepted"] == a["frames"] and a["tilt"][0] <= 0.1 and a["tilt"][1] <= 0.3 and a["rotation"][0] <= 0.1
           and a["rotation"][1] <= 0.3 and abs(fx_err) <= 1 and abs(fy_err) <= 1)
    print(f"# bars (AprilTag: every frame tracked, median <= 0.1°, p95 <= 0.3°; calibration fx, fy within 1 %): "
          f"{'met' if bar else 'NOT MET'}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"states": len(frames), "seed": args.seed, "tracker": rows,
                       "calibration": {"fx_err_pct": fx_err, "fy_err_pct": fy_err, "rms_px": cal.rms,
                                       "views": len(cal.used)}, "bars_met": bar}, fh, indent=1)


if __name__ == "__main__":
    main()
