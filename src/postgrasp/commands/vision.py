"""Camera tracking commands (pip extra ``vision``).

``postgrasp track``              frames -> object pose relative to the palm -> UDP pose datagrams / JSONL
``postgrasp camera calibrate``   intrinsics and distortion from ChArUco board images
``postgrasp camera board``       the ChArUco board and the hand's tags as printable PNGs
``postgrasp render --markers``   rendered frames of the MuJoCo twin (tracking camera) or of the board
``postgrasp render --board SPEC`` (:func:`render_frames`), with the truth and the true intrinsics

OpenCV and MuJoCo are imported only inside the command functions.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..cliutil import Outputs, check_output_folder, check_output_path, write_atomic
from ..errors import ConfigError
from ..vision.tracker import CONFIRM_FRAMES, MAX_CONFIRM_FRAMES  # numpy only: OpenCV is imported by the tracker's use

EXAMPLES = {
    "track": """examples:
  postgrasp track --camera 0 --intrinsics cam.toml --send 127.0.0.1:9870 --preview live.png
  postgrasp track --camera frames/ --intrinsics frames/intrinsics.toml --out poses.jsonl
  postgrasp track --camera run.mp4 --intrinsics cam.toml --zero zero.toml --send 127.0.0.1:9870

Frames of a camera or a video are a sequence: a pose more than --max-jump from the last accepted one
is rejected as a jump until --confirm-frames frames in a row agree on it, then it is the new pose
("event": "reacquired"). A folder of images is unrelated stills, each tracked on its own (no jump
check), unless --sequence says it is a recording. Pose zero is the grasp in the first frame (in a
sequence it must show the object's and the palm's tags; of stills, the first frame that gives a pose);
with --zero FILE it is read from FILE if that exists, else saved there. Exit 0 when a frame gave a
pose, 1 when none did.
""",
    "camera": """examples:
  postgrasp camera board --out board.png                      # print at 100 %: squares 30 mm
  postgrasp camera calibrate --images shots/ --board charuco:7x5:0.03:0.022 --out cam.toml
  postgrasp render --board charuco:7x5:0.03:0.022 --poses 15 --out board-frames/
  postgrasp render --markers --poses 200 --out frames/
""",
}

DEFAULT_BOARD = "charuco:7x5:0.03:0.022"


def register(sub, parser_class, formatter_class) -> None:
    """Add ``track`` and ``camera`` to the CLI."""
    t = sub.add_parser(
        "track",
        help="track the object relative to the palm with a camera; stream or write the poses",
        description="Detect the hand's ArUco tags in each frame, estimate the object's tilt and rotation "
        "relative to the palm (several tags fused; the camera may move), and send each pose as a UDP "
        'datagram {"pose": [tilt, rotation], "stamp": capture time} (the hand config\'s pose stream) '
        "and/or write one JSON line per frame. Rejected frames (tag missing, reprojection error over "
        "the bound, a jump not yet confirmed by --confirm-frames consistent frames) are counted and "
        "reported, never sent; a confirmed jump is reported as re-acquired. Exit 1 when no frame gave a pose.",
        epilog=EXAMPLES["track"],
        formatter_class=formatter_class,
    )
    t.add_argument("--camera", required=True, metavar="SOURCE", help="camera index, video file or folder of images")
    t.add_argument("--intrinsics", required=True, metavar="TOML", help="camera intrinsics (postgrasp camera calibrate)")
    t.add_argument("--send", metavar="HOST:PORT", help="send pose datagrams here")
    t.add_argument("--key-file", metavar="FILE",
                   help="sign every datagram with the shared key in FILE (the hand config's pose_source.key_file)")
    t.add_argument("--out", metavar="JSONL", help='write {"frame", "pose"} (or "pose": null and "reason") per frame')
    t.add_argument("--preview", metavar="PNG", help="write the latest frame with the tags and the pose drawn (every second)")
    t.add_argument("--zero", metavar="TOML", help="pose zero: read it from this file if it exists, else save it there")
    t.add_argument("--layout", metavar="TOML", help="marker layout (default: the MuJoCo twin's, docs/hardware.md)")
    t.add_argument("--axes", nargs="+", default=["tilt", "rotation"], metavar="AXIS",
                   help="pose axes to report (default tilt rotation)")
    t.add_argument("--max-reprojection", type=float, default=1.0, metavar="PX",
                   help="reject frames whose RMS reprojection error exceeds PX (default 1)")
    t.add_argument("--max-jump", type=float, default=10.0, metavar="DEG",
                   help="reject a pose more than DEG from the last accepted one (default 10)")
    t.add_argument("--confirm-frames", type=int, default=CONFIRM_FRAMES, metavar="K",
                   help=f"a jump becomes the new pose after K consistent frames in a row (0: never; default "
                   f"{CONFIRM_FRAMES})")
    kind = t.add_mutually_exclusive_group()
    kind.add_argument("--independent", dest="independent", action="store_const", const=True,
                      help="the frames are unrelated stills: each tracked on its own, no jump check (the default "
                      "for a folder of images)")
    kind.add_argument("--sequence", dest="independent", action="store_const", const=False,
                      help="the frames are a sequence: jumps are checked (the default for a camera or a video)")
    t.add_argument("--quiet", action="store_true", help="do not log each rejected frame on stderr")
    t.set_defaults(func=cmd_track, independent=None)

    c = sub.add_parser(
        "camera",
        help="camera calibration: print the board, calibrate",
        description="Camera intrinsics for the tracker: print a ChArUco board (and the hand's tags), "
        "or calibrate from photos of it (test frames: postgrasp render --board / --markers).",
        epilog=EXAMPLES["camera"],
        formatter_class=formatter_class,
    )
    csub = c.add_subparsers(dest="camera_action", metavar="ACTION", parser_class=parser_class)
    cc = csub.add_parser("calibrate", help="intrinsics and distortion from ChArUco images",
                         epilog=EXAMPLES["camera"], formatter_class=formatter_class)
    cc.add_argument("--images", required=True, metavar="DIR", help="folder of board images")
    cc.add_argument("--board", required=True, metavar="SPEC", help="charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICTIONARY]")
    cc.add_argument("--out", required=True, metavar="TOML", help="write the intrinsics")
    cc.add_argument("--free-k3", action="store_true", help="fit k3 too (wide-angle lenses; default fixed at 0)")
    cc.add_argument("--tangential", action="store_true", help="fit tangential distortion too (default zero)")
    cc.set_defaults(func=cmd_camera_calibrate)
    cb = csub.add_parser("board", help="write the ChArUco board and the hand's tags as PNGs to print",
                         epilog=EXAMPLES["camera"], formatter_class=formatter_class)
    cb.add_argument("--out", required=True, metavar="PNG", help="the board")
    cb.add_argument("--board", default=DEFAULT_BOARD, metavar="SPEC", help=f"board spec (default {DEFAULT_BOARD})")
    cb.add_argument("--markers", metavar="PNG", help="the hand's tags (default: OUT with -markers before .png)")
    cb.add_argument("--layout", metavar="TOML", help="marker layout (default: the MuJoCo twin's)")
    cb.add_argument("--dpi", type=int, default=300, metavar="N", help="print resolution (default 300)")
    cb.set_defaults(func=cmd_camera_board)
    c.set_defaults(func=cmd_camera, camera_action=None)


# ----------------------------------------------------------------------------- shared checks


def _layout(path):
    from ..vision.markers import DEFAULT_LAYOUT, MarkerLayout

    return DEFAULT_LAYOUT if path is None else MarkerLayout.load(path)


def parse_address(text: str, field: str = "--send") -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port), checked."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ConfigError(field, text, "must be HOST:PORT with a port in 1..65535")
    return host, int(port)


def _new_dir(field: str, path: str) -> Path:
    return check_output_folder(field, path, empty=True)


def _publish_dir(tmp: Path, out: Path) -> None:
    """Move a finished temporary folder into place (all of it, or nothing)."""
    if out.exists():
        out.rmdir()
    os.replace(tmp, out)


# ----------------------------------------------------------------------------- track


def cmd_track(args) -> int:
    from ..vision.camera import Intrinsics
    from ..vision.frames import FrameSource
    from ..vision.markers import need_cv2
    from ..vision.tracker import MarkerTracker

    if args.send is None and args.out is None:
        raise ConfigError("--send", None, "give --send HOST:PORT and/or --out FILE.jsonl")
    address = parse_address(args.send) if args.send is not None else None
    key = None
    if args.key_file is not None:
        from ..hardware.pose import load_key

        if address is None:
            raise ConfigError("--key-file", args.key_file, "signs the datagrams of --send; give --send HOST:PORT")
        key = load_key(args.key_file, "--key-file")
    if not 0 <= args.confirm_frames <= MAX_CONFIRM_FRAMES:
        raise ConfigError("--confirm-frames", args.confirm_frames, f"must be an integer in 0..{MAX_CONFIRM_FRAMES}")
    out = check_output_path("--out", args.out, ".jsonl")
    preview = check_output_path("--preview", args.preview, ".png")
    zero_path = check_output_path("--zero", args.zero, ".toml")
    cv2 = need_cv2("track")
    intr = Intrinsics.load(args.intrinsics)
    layout = _layout(args.layout)
    zero = MarkerTracker.load_zero(zero_path) if zero_path is not None and zero_path.exists() else None
    frames = FrameSource(args.camera)
    independent = frames.files is not None if args.independent is None else args.independent

    def new_tracker():
        return MarkerTracker(intr, layout, axes=args.axes, max_reprojection_px=args.max_reprojection,
                             max_jump_deg=args.max_jump, zero=zero, confirm_frames=args.confirm_frames,
                             independent=independent)

    tracker = new_tracker()
    lines: list[str] = []
    sender = None
    t0 = time.perf_counter()
    try:
        first = frames.first()
        intr.check_frame(first.image.shape)
        res = tracker.estimate(first.image)
        if not res.ok and not independent:
            raise ConfigError("--camera", f"{args.camera} ({first.name})",
                              f"the first frame gives no pose: {res.detail}; it must show the hand's tags")
        if address is not None:
            from ..hardware.pose import UdpPoseSender

            sender = UdpPoseSender(*address, key=key)
        tracker = new_tracker()  # afresh: the loop sees the first frame again
        last_preview = -1.0
        for fr in frames:
            res = tracker.estimate(fr.image)
            lines.append(_track_line(fr, res, tracker, args.quiet))
            if res.ok:
                if sender is not None:
                    sender.send(res.pose, stamp=fr.stamp)
                if zero_path is not None and zero is None:
                    write_atomic(zero_path, tracker.zero_toml())
                    zero = tracker.zero
                    print(f"track: saved pose zero to {zero_path}", file=sys.stderr)
            now = time.perf_counter()
            if preview is not None and fr.image is not None and now - last_preview >= 1.0:
                write_atomic(preview, preview_png(cv2, fr.image, tracker, res))
                last_preview = now
    except KeyboardInterrupt:
        print("track: interrupted", file=sys.stderr)
    finally:
        frames.close()
        if sender is not None:
            sender.close()
    if out is not None:
        write_atomic(out, "".join(line + "\n" for line in lines))
    dt = time.perf_counter() - t0
    what = "independent stills" if independent else "a sequence"
    print(f"track: {len(lines)} frames ({what}) in {dt:.1f} s ({len(lines) / max(dt, 1e-9):.1f} frames/s); "
          f"{tracker.summary()}" + (f"; wrote {out}" if out is not None else ""))
    if tracker.accepted == 0:
        print(f"track: no frame gave a pose ({tracker.summary()})", file=sys.stderr)
        return 1
    return 0


def _track_line(fr, res, tracker, quiet: bool) -> str:
    """The JSON line of one frame (and its message on stderr: a rejection unless ``quiet``, a re-acquisition)."""
    if res.ok:
        line = {"frame": fr.name, "pose": [round(float(v), 6) for v in res.pose]}
        if res.event is not None:
            line["event"] = res.event
            print(f"track: {fr.name} re-acquired: {tracker.confirm_frames} consecutive frames agree on the new pose "
                  f"{np.round(res.pose, 2).tolist()}", file=sys.stderr)
        return json.dumps(line)
    if not quiet:
        print(f"track: {fr.name} rejected ({res.reason}): {res.detail}", file=sys.stderr)
    return json.dumps({"frame": fr.name, "pose": None, "reason": res.reason})


def preview_png(cv2, image, tracker, res) -> bytes:
    """The frame with the detected tags outlined and the pose (or the rejection) written on it."""
    img = image.copy()
    corners, ids, _ = tracker.detector.detectMarkers(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    if ids is not None:
        cv2.aruco.drawDetectedMarkers(img, corners, ids)
    if res.ok:
        text = "  ".join(f"{a} {v:+.2f} deg" for a, v in zip(tracker.axes, res.pose)) + f"  ({res.reprojection_px:.2f} px)"
        colour = (30, 120, 30)
    else:
        text = f"rejected: {res.reason}"
        colour = (40, 40, 200)
    cv2.rectangle(img, (0, 0), (img.shape[1], 34), (255, 255, 255), -1)
    cv2.putText(img, text, (8, 23), cv2.FONT_HERSHEY_SIMPLEX, 0.6, colour, 1, cv2.LINE_AA)
    ok, buf = cv2.imencode(".png", img)
    return buf.tobytes()


# ----------------------------------------------------------------------------- camera calibrate / board


def cmd_camera_calibrate(args) -> int:
    from ..vision.camera import BoardSpec, calibrate_camera
    from ..vision.frames import FrameSource

    out = check_output_path("--out", args.out, ".toml")
    board = BoardSpec.parse(args.board)
    if not Path(args.images).is_dir():
        raise ConfigError("--images", args.images, "is not a folder")
    src = FrameSource(args.images, field="--images")
    unreadable = [f.name for f in src if f.image is None]
    if unreadable:
        raise ConfigError("--images", unreadable[0], "cannot be read as an image")
    res = calibrate_camera(((f.name, f.image) for f in src), board, fix_k3=not args.free_k3,
                           zero_tangent=not args.tangential)
    intr = res.intrinsics
    K = intr.K
    print(f"# {len(res.used)} views of {board} ({len(res.skipped)} skipped), image {intr.width}x{intr.height}")
    for name, why in res.skipped:
        print(f"#   skipped {name}: {why}")
    print(f"fx {K[0, 0]:.3f}  fy {K[1, 1]:.3f}  cx {K[0, 2]:.3f}  cy {K[1, 2]:.3f} px")
    print("distortion " + " ".join(f"{v:+.5f}" for v in intr.dist))
    print(f"RMS reprojection error {res.rms:.4f} px (worst view {max(res.view_errors):.4f} px, "
          f"{res.used[int(np.argmax(res.view_errors))]})")
    write_atomic(out, f"# postgrasp camera calibrate --images {args.images} --board {args.board}\n" + intr.dumps())
    print(f"wrote {out}")
    return 0


def cmd_camera_board(args) -> int:
    from ..vision.camera import BoardSpec
    from ..vision.markers import need_cv2

    outputs = Outputs()
    out = outputs.file("--out", args.out, ".png")
    mk = outputs.file("--markers", args.markers or str(out.with_name(out.stem + "-markers.png")), ".png")
    cv2 = need_cv2("camera board")
    if not 72 <= args.dpi <= 1200:
        raise ConfigError("--dpi", args.dpi, "must be in 72..1200")
    board = BoardSpec.parse(args.board)
    layout = _layout(args.layout)
    px_m = args.dpi / 0.0254
    board_png = cv2.imencode(".png", board.image(int(round(board.square * px_m)), 0.5))[1].tobytes()
    sheet = markers_sheet(cv2, layout, px_m)
    outputs.add(out, board_png)
    outputs.add(mk, cv2.imencode(".png", sheet)[1].tobytes())
    outputs.commit()
    w, h = board.size_m()
    print(f"wrote {out}: {board}, {w * 1000:.0f} x {h * 1000:.0f} mm at {args.dpi} dpi (print at 100 %, "
          f"then measure a square: the --board spec must hold the printed size)")
    print(f"wrote {mk}: tags {', '.join(str(m.id) for m in layout.markers)} ({layout.dictionary}, "
          f"{layout.size * 1000:g} mm); stick each where the layout says:")
    for m in layout.markers:
        print(f"  tag {m.id:3d} on the {m.body:6s} at {np.round(np.array(m.center) * 1000, 1).tolist()} mm, "
              f"image right along {list(m.right)}, up along {list(m.up)}")
    return 0


def markers_sheet(cv2, layout, px_m: float) -> np.ndarray:
    """The layout's tags side by side at print scale, each with its id and body written under it."""
    from ..vision.markers import dictionary

    d = dictionary(layout.dictionary)
    side = int(round(layout.size * px_m))
    gap = side // 3
    tiles = []
    for m in layout.markers:
        tag = cv2.aruco.generateImageMarker(d, m.id, side, borderBits=1)
        tile = np.full((side + 2 * gap, side + 2 * gap), 255, np.uint8)
        tile[gap:gap + side, gap:gap + side] = tag
        cv2.putText(tile, f"{m.id} {m.body}", (gap, side + gap + int(gap * 0.7)), cv2.FONT_HERSHEY_SIMPLEX,
                    max(0.4, gap / 60), 0, max(1, gap // 30), cv2.LINE_AA)
        tiles.append(tile)
    return np.concatenate(tiles, axis=1)


# ----------------------------------------------------------------------------- render --markers / --board


def cmd_camera(args) -> int:
    raise ConfigError("camera", getattr(args, "camera_action", None), "needs an action: calibrate or board")


def add_render_args(r) -> None:
    """``render --markers | --board SPEC --poses N [--seed S]`` (``--out`` is then a folder)."""
    what = r.add_mutually_exclusive_group()
    what.add_argument("--markers", action="store_true",
                      help="frames of the hand with tags from the tracking camera at --poses random reachable "
                      "states (frame 0 the reset grasp) into the folder --out, with truth.jsonl and intrinsics.toml "
                      "(pip extra vision)")
    what.add_argument("--board", metavar="SPEC", help="frames of the ChArUco board SPEC at --poses random poses into "
                      "the folder --out, with intrinsics.toml (pip extra vision)")
    r.add_argument("--poses", type=int, default=20, metavar="N", help="frames for --markers or --board (default 20)")
    r.add_argument("--seed", type=int, default=0, metavar="S", help="seed for --markers or --board (default 0)")


def render_frames(args) -> int:
    """``--markers`` or ``--board SPEC`` with ``--poses N --out DIR [--seed S] [--config FILE]``: the
    frames, ``intrinsics.toml`` and (markers) ``truth.jsonl``, written to a temporary folder and moved
    into place when complete."""
    from ..vision.camera import BoardSpec
    from ..vision.markers import DEFAULT_LAYOUT, need_cv2

    out = _new_dir("--out", args.out)
    cv2 = need_cv2("render")
    if not 1 <= args.poses <= 100000:
        raise ConfigError("--poses", args.poses, "must be >= 1")
    if args.seed < 0:
        raise ConfigError("--seed", args.seed, "must be >= 0")
    board = BoardSpec.parse(args.board) if args.board is not None else None
    from ..cliutil import Progress, load_config_args
    from ..plants.mujoco.render import choose_gl

    choose_gl()  # before MuJoCo is imported
    from ..plants.mujoco.markers import BoardScene, MarkerScene, TrackingCamera, board_frames, marker_frames

    camera = TrackingCamera()
    progress = Progress("render", unit="frame")  # a bar with an ETA, on a terminal only
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    t0 = time.perf_counter()
    try:
        progress(0, args.poses)
        if board is not None:
            scene = BoardScene(board, camera)
            for k, (name, img) in enumerate(board_frames(scene, args.poses, args.seed), 1):
                cv2.imwrite(str(tmp / name), img)
                progress(k, args.poses)
            what = f"{args.poses} views of {board}"
        else:
            from ..plants.mujoco.plant import MujocoPlant
            from dataclasses import replace

            cfg = load_config_args(args, kind="mujoco")
            plant = MujocoPlant.from_config(cfg.replace(plant=replace(cfg.plant, noise_sd=0.0)), seed=args.seed)
            scene = MarkerScene(plant, DEFAULT_LAYOUT, camera)
            truth = []
            for k, (name, img, ang) in enumerate(marker_frames(scene, args.poses, args.seed), 1):
                cv2.imwrite(str(tmp / name), img)
                progress(k, args.poses)
                truth.append(json.dumps({"frame": name, "pose": [round(float(v), 6) for v in ang]}) + "\n")
            (tmp / "truth.jsonl").write_text("".join(truth))
            (tmp / "layout.toml").write_text(DEFAULT_LAYOUT.dumps())
            what = f"{args.poses} frames of the MuJoCo hand at random reachable states (frame 0 the reset grasp)"
        scene.close()
        (tmp / "intrinsics.toml").write_text("# the tracking camera's true intrinsics (rendered)\n"
                                             + camera.intrinsics().dumps())
        _publish_dir(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    print(f"wrote {out}/: {what}, {camera.width}x{camera.height}, {time.perf_counter() - t0:.1f} s, "
          f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}")
    return 0
