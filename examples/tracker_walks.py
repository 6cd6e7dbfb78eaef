"""The tracker on frames of several walks with jumps between them: frames rejected before and after
re-acquisition (issue #19, "a tracker that re-acquires"; docs/hardware.md, "Camera tracking").

Frames: the tracking camera (640x480) on the MuJoCo twin, ``--walks`` walks of ``--frames`` random
reachable states each (seeds 0, 1, ...; each walk starts at the reset grasp, pose zero, so the step
from the end of one walk to the start of the next is a jump, as a re-grasp is), rendered in process and
concatenated.  Each is tracked as a sequence with K = 0 (never re-acquire: the tracker before #19),
K = 3 (the default) and K = 1, and as independent stills; accuracy is |tracked - physics| on the
accepted frames.  The twin's walks span only about ±5° and step at most ~8° (a return to the reset
grasp), so the jump bound is ``--max-jump 2`` by default here (the tracker's default, 10°, sees no jump
in these frames): the steps over 2° stand for re-grasps and slips.

    MUJOCO_GL=egl python examples/tracker_walks.py               # 4 walks x 50 frames (~40 s)
    python examples/tracker_walks.py --walks 2 --frames 20
"""

from __future__ import annotations

import argparse

import numpy as np


def render(walks: int, frames: int):
    """[(image, truth)] of ``walks`` walks of ``frames`` states each."""
    from postgrasp.plants.mujoco.render import choose_gl

    choose_gl()
    from postgrasp.plants.mujoco.markers import MarkerScene, TrackingCamera, marker_frames
    from postgrasp.plants.mujoco.plant import MujocoPlant
    from postgrasp.vision.markers import DEFAULT_LAYOUT

    camera = TrackingCamera()
    out = []
    for seed in range(walks):
        scene = MarkerScene(MujocoPlant(noise_sd=0.0), DEFAULT_LAYOUT, camera)
        out += [(img, np.asarray(t, float)) for _, img, t in marker_frames(scene, frames, seed)]
        scene.close()
    return camera.intrinsics(), out


def track(intr, frames, **options) -> dict:
    """Track ``frames`` with one tracker: counts and the accuracy of the accepted frames."""
    from postgrasp.vision.tracker import MarkerTracker

    tr = MarkerTracker(intr, **options)
    err = []
    for img, truth in frames:
        r = tr.estimate(img)
        if r.ok:
            err.append(np.abs(r.pose - truth))
    e = np.array(err)
    return {"accepted": tr.accepted, "rejected": dict(tr.rejected), "reacquired": tr.reacquired,
            "median": np.median(e, axis=0), "p95": np.percentile(e, 95, axis=0), "max": e.max(axis=0)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--walks", type=int, default=4)
    ap.add_argument("--frames", type=int, default=50, help="frames per walk")
    ap.add_argument("--max-jump", type=float, default=2.0, help="the tracker's jump bound (degrees; default 2)")
    args = ap.parse_args()
    intr, frames = render(args.walks, args.frames)
    truth = np.array([t for _, t in frames])
    steps = np.max(np.abs(np.diff(truth, axis=0)), axis=1)
    print(f"# {len(frames)} frames: {args.walks} walks x {args.frames} (seeds 0..{args.walks - 1}); "
          f"{int(np.sum(steps > args.max_jump))} true steps over the {args.max_jump:g}° jump bound (largest {steps.max():.1f}°)")
    print("mode                         accepted  jump-rejected  re-acquired  tilt med/p95/max (°)  "
          "rotation med/p95/max (°)")
    for label, opts in (("sequence, K = 0 (before #19)", {"confirm_frames": 0}),
                        ("sequence, K = 3 (default)", {}), ("sequence, K = 1", {"confirm_frames": 1}),
                        ("independent stills", {"independent": True})):
        r = track(intr, frames, max_jump_deg=args.max_jump, **opts)
        acc = "  ".join(f"{r['median'][i]:.3f}/{r['p95'][i]:.3f}/{r['max'][i]:.3f}" for i in range(2))
        print(f"{label:28s} {r['accepted']:8d}  {r['rejected'].get('jump', 0):13d}  {r['reacquired']:11d}  "
              f"{acc.replace('  ', '     ', 1)}   other rejections {({k: v for k, v in r['rejected'].items() if k != 'jump'}) or 'none'}")


if __name__ == "__main__":
    main()
