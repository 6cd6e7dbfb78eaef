"""``postgrasp run`` (the real-time loop on a hand), ``postgrasp hand check`` and ``postgrasp log summary|export|plot``.

The hardware back-ends (``dynamixel_sdk``, ``mcap``) are imported inside the
command functions only.
"""

from __future__ import annotations

import sys

from ..errors import ConfigError

EXAMPLES_RUN = """examples:
  postgrasp run --config examples/hand-emulated.toml --dry-run      # plan and log, never command
  postgrasp run --config hand.toml --target 15 -8 --log run.mcap
  postgrasp log summary run.mcap
"""

EXAMPLES_HAND = """examples:
  postgrasp hand check --config hand.toml              # servos and pose stream, nothing moves
  postgrasp hand check --config hand.toml --listen 3

Pings every servo and prints its present position in degrees (through the
transmission: use it to calibrate zero_ticks), current and hardware errors,
and listens to the pose source.  Writes nothing that moves a servo (only the
indirect addresses of the status read, if they differ).  Exit 0 when every
servo answers inside the motor range without errors and valid poses arrive
from one stream, else 3: also when a datagram came from a sender not allowed,
failed its HMAC, came from a second stream, or was a jump, a replay or malformed
(the stream is not the one configured, or not sound).
"""

EXAMPLES_LOG = """examples:
  postgrasp log summary run.mcap
  postgrasp log export run.mcap --csv run-csv/
  postgrasp log export run.mcap --ros2 run-bag/     # a ROS 2 bag (pip install 'postgrasp[ros2]')
  postgrasp log plot run.mcap --out run.png
"""


def register(sub, parser_class, formatter_class) -> None:
    r = sub.add_parser(
        "run",
        help="run the real-time loop on a hand (Dynamixel servos, a pose stream) or its simulation",
        description="Observe, plan, command and wait until the pose reaches the target, with the paper's stop "
        "rules, a decision deadline, a watchdog, command clamping and clean stops on SIGINT, SIGTERM, SIGHUP "
        "and SIGQUIT. The serial port is locked for the run: a second process on it is refused (exit 2). "
        "The hand config names the motor backend, the pose source, the transmission, limits and rates "
        "(see docs/hardware.md).",
        epilog=EXAMPLES_RUN,
        formatter_class=formatter_class,
    )
    r.add_argument("--config", required=True, metavar="FILE", help="the hand config (TOML; postgrasp hand check checks it)")
    r.add_argument("--target", type=float, nargs="+", metavar="DEG", help="target pose (default: runtime.target)")
    r.add_argument("--dry-run", action="store_true",
                   help="never enable torque nor command: plan from the live pose, predict each next pose with the "
                   "effect table, print and log the predicted episode (exit 0 when it reaches the threshold)")
    r.add_argument("--log", metavar="MCAP", help="write every step to this MCAP file")
    r.add_argument("--fsync", action="store_true", help="fsync the log after every step")
    r.add_argument("--quiet", action="store_true", help="print only the stop line")
    r.add_argument("--online", nargs="?", const="optimistic", metavar="METHOD",
                   help="learn the effect table online (optimistic, thompson, bayes, median or off; default: the hand "
                        "config's [planner] online, else the planner config's [online] method)")
    r.add_argument("--save-model", metavar="TOML",
                   help="write the learned table (and its covariance) as a planner config, to start the next run warm")
    from .liveopts import add_live_args

    add_live_args(r)
    r.set_defaults(func=cmd_run)

    h = sub.add_parser(
        "hand",
        help="check a hand (servos, transmission, pose stream; nothing moves) or calibrate its effect table",
        description="Check a hand config against the hardware without moving anything.",
        epilog=EXAMPLES_HAND,
        formatter_class=formatter_class,
    )
    hsub = h.add_subparsers(dest="hand_action", metavar="ACTION", parser_class=parser_class)
    hc = hsub.add_parser("check", help="read every servo and listen to the pose source", epilog=EXAMPLES_HAND,
                         formatter_class=formatter_class)
    hc.add_argument("--config", required=True, metavar="FILE", help="the hand config (TOML)")
    hc.add_argument("--listen", type=float, default=1.0, metavar="S", help="seconds to listen for poses (default 1)")
    h.set_defaults(func=cmd_hand)
    from .hand_calibrate import register as register_calibrate

    register_calibrate(hsub, formatter_class)

    lg = sub.add_parser(
        "log",
        help="summarise, export (CSV) or plot an MCAP log of run or simulate",
        description="Read a postgrasp MCAP log (also one cut short by a killed process).",
        epilog=EXAMPLES_LOG,
        formatter_class=formatter_class,
    )
    lsub = lg.add_subparsers(dest="log_action", metavar="ACTION", parser_class=parser_class)
    log_help = "the MCAP log of postgrasp run or simulate --log (also one cut short by a killed process)"
    s = lsub.add_parser("summary", help="print the episode, its stop reason, metrics, faults and timing",
                        epilog=EXAMPLES_LOG, formatter_class=formatter_class)
    s.add_argument("file", help=log_help)
    e = lsub.add_parser("export", help="write steps.csv and faults.csv (--csv) or a ROS 2 bag (--ros2)",
                        epilog=EXAMPLES_LOG, formatter_class=formatter_class)
    e.add_argument("file", help=log_help)
    e.add_argument("--csv", metavar="DIR", help="write steps.csv and faults.csv in this folder (created if needed)")
    e.add_argument("--ros2", metavar="DIR", help="write a ROS 2 bag (rosbag2 folder with standard messages: "
                   "JointState, /tf, PoseStamped, /rosout, String) in this new or empty folder (pip extra 'ros2')")
    e.add_argument("--ros2-storage", choices=("mcap", "sqlite3"), default="mcap",
                   help="the bag's storage (default mcap; sqlite3 for ROS 2 Humble without the mcap plugin)")
    p = lsub.add_parser("plot", help="draw the paper-style figure of the logged episode (and the servos' "
                        "commanded and measured positions and currents, when logged)", epilog=EXAMPLES_LOG,
                        formatter_class=formatter_class)
    p.add_argument("file", help=log_help)
    p.add_argument("--out", required=True, metavar="PNG", help="output figure")
    lg.set_defaults(func=cmd_log)


def cmd_run(args) -> int:
    from ..cliutil import check_output_path
    from ..hardware.config import load_hand_config
    from ..hardware.runtime import Runtime, make_io
    from ..problem import check_pose

    logp = check_output_path("--log", args.log, ".mcap")
    modelp = check_output_path("--save-model", args.save_model, ".toml")
    hand = load_hand_config(args.config)
    if args.online is not None:
        from dataclasses import replace

        hand = replace(hand, planner=hand.planner.replace(online=replace(hand.planner.online, method=args.online)))
    if modelp is not None and not hand.planner.online.enabled:
        raise ConfigError("--save-model", args.save_model, "needs online learning (--online or [planner] online)")
    target = None if args.target is None else check_pose("--target", args.target, hand.planner.n_axes)
    if target is None and hand.runtime.target is None and hand.planner.task.target is None:
        raise ConfigError("--target", None, "is required (the hand config has no runtime.target)")
    backend, source, _follower = make_io(hand)  # opens nothing
    names = hand.planner.actions.names

    def show(rec):
        act = "" if rec.plan is None else f"  {names[rec.plan.first]:>4}  J {rec.plan.cost:8.3f}"
        say(f"{rec.k:3d}  pose {' '.join(f'{v:8.3f}' for v in rec.pose)}  error {rec.error:6.3f}{act}  "
            f"refs {' '.join(f'{v:6.2f}' for v in rec.refs)}  {rec.timings.get('step', 0):6.1f} ms")

    rt = Runtime(hand, backend, source, target=target, dry_run=args.dry_run, on_step=None if args.quiet else show)
    rt.claim()  # the serial port's lock, then the pose socket: a refusal (exit 2) before anything is written
    try:
        res = _run(args, hand, rt, logp)
    except BaseException:
        rt.release()
        raise
    stream = sys.stdout if res.success else sys.stderr
    from ..io.mcap.export import stop_text

    dry = "dry run, the table's predicted episode (nothing moved): " if args.dry_run else ""
    say(f"postgrasp run: {dry}{stop_text(res.reason, res.message)}", stream)
    if logp is not None:
        say(f"# log: {logp}")
    if modelp is not None and rt.model is not None:
        from ..cliutil import write_atomic
        from ..io.config import dump_config

        learned = rt.model.learned_config(hand.planner).replace(name=f"{hand.planner.name}-learned")
        write_atomic(modelp, f"# Effect table learned online ({rt.model.name}) by: postgrasp {' '.join(sys.argv[1:])}\n"
                     + dump_config(learned))
        say(f"# learned table: {modelp}")
    return res.exit_code


def _run(args, hand, rt, logp):
    """Start the live view and the log (once every refusal is behind), run the episode."""
    from ..cliutil import command_line
    from ..hardware.runtime import file_size_errors
    from .liveopts import start_live, stop_live

    live = start_live(args, hand.planner.effects.axes, f"postgrasp run {hand.name}")
    try:
        with file_size_errors():  # a file-size limit at the header is an error line (exit 2), not SIGXFSZ
            if logp is not None or live is not None:
                from ..io.mcap import EpisodeLogger

                rt.logger = EpisodeLogger(logp, hand.planner, rt.target, source="run", hand=hand.raw,
                                          fsync=args.fsync, dry_run=bool(args.dry_run), config_file=str(args.config),
                                          max_steps=rt.max_steps, command=command_line(args), live=live)
            if not args.quiet:
                say(f"# {hand.name}: backend {hand.motors.backend}, pose source {hand.pose_source.kind}, "
                    f"target {[float(v) for v in rt.target]}{' (dry run)' if args.dry_run else ''}")
            return rt.run()
    finally:
        stop_live(live)


def say(text: str, stream=None) -> None:
    """Print a line, flushed; a standard stream that is gone (a closed terminal after a hangup, a closed
    pipe) is silenced instead of ending the run before its clean stop."""
    stream = sys.stdout if stream is None else stream
    try:
        print(text, file=stream, flush=True)
    except OSError:
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), stream.fileno())


def cmd_hand(args) -> int:
    from ..hardware import HardwareError
    from ..hardware.config import load_hand_config
    from ..hardware.motors import describe_error_bits
    from ..hardware.runtime import make_io

    if getattr(args, "hand_action", None) != "check":
        raise ConfigError("hand", getattr(args, "hand_action", None), "needs an action: check or calibrate")
    if not args.listen > 0:
        raise ConfigError("--listen", args.listen, "must be > 0")
    hand = load_hand_config(args.config)
    cfg = hand.planner
    backend, source, _ = make_io(hand)
    source.open()  # a taken port is a ConfigError (exit 2) before the bus is touched
    problems: list[str] = []
    try:
        try:
            st = backend.open(configure=False)
        except HardwareError as exc:
            print(f"postgrasp hand check: servos: {exc}", file=sys.stderr)
            return 3
        try:
            lo, hi = cfg.motors.lower, cfg.motors.upper
            print(f"# {hand.name}: backend {hand.motors.backend}, motor range [{lo:g}, {hi:g}]°")
            print(f"{'motor':<8} {'id':>3} {'position °':>11} {'current mA':>11}  status")
            servos = hand.servos or [None] * len(backend.names)
            for j, (name, s) in enumerate(zip(backend.names, servos)):
                pos, bits = float(st.positions[j]), st.errors[j]
                status = []
                if bits:
                    status.append(f"hardware error 0x{bits:02x} ({describe_error_bits(bits)})")
                if not cfg.motors.contains([pos]):
                    status.append(f"outside the motor range [{lo:g}, {hi:g}]°")
                problems += [f"{name}: {x}" for x in status]
                sid = "" if s is None else str(s.id)
                print(f"{name:<8} {sid:>3} {pos:11.2f} {float(st.currents[j]):11.1f}  {'; '.join(status) or 'ok'}")
        finally:
            backend.close(None)
        problems += _listen(source, hand, args.listen)
    finally:
        source.close()
    if problems:
        print("postgrasp hand check: " + "; ".join(problems), file=sys.stderr)
        return 3
    print("postgrasp hand check: ok")
    return 0


#: Rejections that fail ``hand check``: not the configured stream, or not a sound one.
CHECK_FAILS = ("sender", "auth", "second_stream", "jump", "replay", "malformed")


def _listen(source, hand, seconds: float) -> list[str]:
    """Listen to the pose source for ``seconds``, print what came, return the problems."""
    import time

    import numpy as np

    from ..hardware.pose import UdpPoseSource

    end = time.monotonic() + seconds
    n, last, rejected, detail = 0, None, {}, {}
    after = time.monotonic()
    while time.monotonic() < end:
        r = source.wait(after, min(end, time.monotonic() + 0.05))
        for rej in source.rejections():
            rejected[rej.reason] = rejected.get(rej.reason, 0) + 1
            detail.setdefault(rej.reason, rej.detail)
        if r is not None:
            n, last, after = n + 1, r, r.received
            if hand.pose_source.kind == "plant":
                time.sleep(0.01)  # a simulated source answers at once: sample it at 100 Hz
    kind, axes = hand.pose_source.kind, ", ".join(hand.planner.effects.axes)
    rej = ", ".join(f"{k} x{v}" for k, v in sorted(rejected.items())) or "none"
    stream = source.stream if isinstance(source, UdpPoseSource) else None
    origin = f" from {stream[0]}:{stream[1]}" if stream is not None else ""
    problems = []
    if last is None:
        problems.append(f"pose source: no valid pose in {seconds:g} s (rejected: {rej})")
        print(f"pose source {kind}: no valid pose in {seconds:g} s{origin}; rejected: {rej}")
    else:
        print(f"pose source {kind}: {n} valid poses in {seconds:g} s, last "
              f"{np.round(last.pose, 3).tolist()}° ({axes}){origin}; rejected: {rej}")
    problems += [f"pose source: {k} x{rejected[k]} ({detail[k]})" for k in CHECK_FAILS if k in rejected]
    return problems


def cmd_log(args) -> int:
    from ..cliutil import Outputs
    from ..io.mcap import log_episode, read_log, summary_text

    action = getattr(args, "log_action", None)
    if action is None:
        raise ConfigError("log", None, "needs an action: summary, export or plot")
    outputs = Outputs()
    if action == "export":
        if args.csv is None and args.ros2 is None:
            raise ConfigError("log export", args.file, "needs an output: --csv DIR and/or --ros2 DIR")
        folder = outputs.folder("--csv", args.csv)
        bag = outputs.folder("--ros2", args.ros2, empty=True)
        if bag is not None:
            from ..io.ros2 import check_rosbags

            check_rosbags("--ros2", args.ros2)  # before reading the log: the one line of a missing extra
    if action == "plot":
        out = outputs.file("--out", args.out, ".png")
    log = read_log(args.file)
    if action == "summary":
        sys.stdout.write(summary_text(log))
        return 0
    if action == "export":
        return _export(log, args, outputs, folder, bag)
    if action == "plot":
        from ..plots import figure_png

        ep, cfg = log_episode(log)
        title = f"{log.meta.get('name', '')} ({log.meta.get('source', '')}), target {log.meta.get('target')}, " \
                f"{ep.reason}"
        outputs.add(out, figure_png(ep, cfg, title, servos=servo_series(log)))
        outputs.commit()
        print(f"wrote {out}")
        return 0
    raise ConfigError("log", action, "needs an action: summary, export or plot")


def _export(log, args, outputs, folder, bag) -> int:
    """``log export``: the CSV files (staged, then all at once) and/or the ROS 2 bag (temp folder, then renamed)."""
    import tempfile
    from pathlib import Path

    from ..io.mcap import export_csv

    summary = None
    if bag is not None:
        from ..io.ros2 import export_ros2

        if not log.observations:  # checked before anything is written, --csv included
            raise ConfigError("--ros2", args.ros2, f"{log.path} has no /postgrasp/observation message: a ROS 2 "
                              "bag needs at least one")
    if folder is not None:
        with tempfile.TemporaryDirectory() as tmp:
            for f in export_csv(log, tmp):
                outputs.add(folder / f.name, Path(f).read_bytes())
    if bag is not None:
        summary = export_ros2(log, bag, storage=args.ros2_storage)
    try:
        written = outputs.commit()
    except BaseException:
        if summary is not None:  # all or nothing: no bag without its CSV files
            import shutil

            shutil.rmtree(summary.path, ignore_errors=True)
        raise
    if written:
        print("wrote " + ", ".join(str(f) for f in written))
    if summary is not None:
        print("wrote ROS 2 bag " + summary.text())
    return 0


def servo_series(log) -> dict | None:
    """The servos' commanded references, measured positions (degrees) and currents (mA) per observation.

    None when the log has no measured positions (a simulated run logs only the references).
    """
    import numpy as np

    obs = sorted(log.observations, key=lambda o: int(o["k"]))
    if not any(o.get("present") for o in obs):
        return None
    M = len(log.meta["motors"])

    def column(key):
        return np.array([o.get(key) or [np.nan] * M for o in obs], dtype=float)

    return {"k": np.array([int(o["k"]) for o in obs]), "commanded": column("refs"), "measured": column("present"),
            "currents": column("currents") if any(o.get("currents") for o in obs) else None,
            "motors": list(log.meta["motors"])}
