"""``postgrasp hand calibrate``: identify the effect table on the hand, through the runtime's loop and safety.

The probing is :mod:`postgrasp.hardware.probing`; this module parses, checks everything that can be
checked before the bus is touched, runs the :class:`~postgrasp.hardware.runtime.Runtime` with the
probing policy, and writes the planner config.  The hardware back-ends are imported inside the
command function only.
"""

from __future__ import annotations

import os
import sys

from ..errors import ConfigError
from .calibrate import add_online_prior_arg, with_online_prior

EXAMPLES = """examples:
  postgrasp hand calibrate --config hand.toml --starts 10 --dry-run                   # the probe plan; nothing moves
  postgrasp hand calibrate --config hand.toml --starts 10 --out table.toml --log calib.mcap
  postgrasp hand calibrate --config hand.toml --starts 10 --out table.toml --log calib.mcap   # again: resumes

From the grasp the hand holds, random walks to N start states inside the motor range; every action
probed once from each start and the start restored, then walked to again before the next probe
(--probe-start walk, the default: every probe has its start's walk as history, as postgrasp
calibrate's snapshots; restore skips that); probes whose pose jumped or was lost or whose motion did not
settle are rejected and counted. The
table (median), its spread, a 95 % confidence interval per entry and the probes kept go to --out, a
planner config for [planner] file = "table.toml". Every probe goes to --log as it happens: a stopped
calibration (Ctrl-C, a watchdog, a kill) rerun with the same command resumes from the log without
probing again what it holds (--fresh starts over). It ends at the grasp references it started from and
prints where the object is: if it did not come back within --restore-tol of its start, grasp it again
before postgrasp run (on the table twin: restart the twin).

exit codes: 0 done, 2 bad input (nothing moved), 3 safety stop, 130 SIGINT, 143 SIGTERM.
"""


def register(hsub, formatter_class) -> None:
    """Add ``calibrate`` to the ``hand`` group."""
    c = hsub.add_parser("calibrate", help="identify the action-effect table on the hand (probes through the runtime)",
                        description="Identify the action-effect table on the hand through the same loop and safety "
                        "as postgrasp run, and write it as a planner config.",
                        epilog=EXAMPLES, formatter_class=formatter_class)
    c.add_argument("--config", required=True, metavar="FILE", help="the hand config (TOML)")
    c.add_argument("--starts", type=int, default=10, metavar="N", help="start states (default 10)")
    c.add_argument("--walk", type=int, default=4, metavar="W", help="random-walk length to each start (default 4)")
    c.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the walks (default 0)")
    c.add_argument("--out", metavar="TOML", help="write the calibrated planner config (needed unless --dry-run)")
    c.add_argument("--log", metavar="MCAP", help="log every step and probe here; rerun to resume from it")
    c.add_argument("--fresh", action="store_true", help="replace --log instead of resuming from it")
    c.add_argument("--restore-tol", type=float, default=1.0, metavar="DEG",
                   help="largest |restored − before| pose, any axis, before the start is established again "
                   "(default 1)")
    c.add_argument("--probe-start", choices=("walk", "restore"), default="walk",
                   help="how each probe after a start's first reaches the start: walk (back to the grasp and the "
                   "start's walk again, as postgrasp calibrate; default) or restore (the previous probe's reversal "
                   "only: a third of the moves, biased on a hand with hysteresis)")
    add_online_prior_arg(c)
    c.add_argument("--dry-run", action="store_true", help="list the probe plan (reads the servos), move nothing")
    c.add_argument("--quiet", action="store_true", help="no line per probe")
    c.set_defaults(func=cmd_hand_calibrate)


def cmd_hand_calibrate(args) -> int:
    import numpy as np

    from ..calibration_config import config_text
    from ..cliutil import Progress, check_output_path, require_extra, write_atomic
    from ..hardware.config import load_hand_config
    from ..hardware.probing import HandCalibration, ProbePlan, ProbePolicy, check_log, log_home, logged_probes
    from ..hardware.runtime import Runtime, make_io
    from ..loop import StopRules

    for flag, value, lo in (("--starts", args.starts, 1), ("--walk", args.walk, 0), ("--seed", args.seed, 0)):
        if value < lo:
            raise ConfigError(flag, value, f"must be >= {lo}")
    if not args.restore_tol > 0:
        raise ConfigError("--restore-tol", args.restore_tol, "must be > 0")
    out = check_output_path("--out", args.out, ".toml")
    logp = check_output_path("--log", args.log, ".mcap")
    if logp is not None:
        require_extra("--log", args.log, "mcap")  # before the bus is touched
    if out is None and not args.dry_run:
        raise ConfigError("--out", None, "is required (the calibrated planner config), or --dry-run")
    hand = load_hand_config(args.config)
    cfg = hand.planner
    old = None
    if logp is not None and logp.exists() and not args.fresh:
        from ..io.mcap import read_log

        old = read_log(logp)
        check_log(old, cfg, args.starts, args.walk, args.seed, args.probe_start)
    home = None if old is None else log_home(old)
    backend, source, _follower = make_io(hand)  # opens nothing
    names = cfg.actions.names
    command = (f"postgrasp hand calibrate --config {args.config} --starts {args.starts} --walk {args.walk} "
               f"--seed {args.seed} --probe-start {args.probe_start}" + (" --online-prior" if args.online_prior else ""))

    if args.dry_run:
        if home is None:
            from ..hardware import HardwareError

            try:
                st = backend.open(configure=False)
            except HardwareError as exc:
                print(f"postgrasp hand calibrate: servos: {exc}", file=sys.stderr)
                return 3
            backend.close(None)
            home = np.clip(np.round(np.asarray(st.positions, dtype=float), 6), cfg.motors.lower, cfg.motors.upper)
        plan = ProbePlan(cfg, home, args.starts, args.walk, args.seed, args.probe_start)
        done = {(r.start, r.action) for r in logged_probes(old, plan)} if old is not None else set()
        sys.stdout.write(plan.describe(done))
        return 0

    progress = Progress("hand calibrate", not args.quiet, unit="probe")  # a bar with an ETA, on a terminal only
    if progress.enabled:
        import tqdm  # noqa: F401 (now, not inside a decision: its deadline)

    def show(rec) -> None:
        if args.quiet:
            return
        change = " ".join(f"{v:+7.3f}" for v in rec.after - rec.before)
        hyst = float(np.max(np.abs(rec.restored - rec.before)))
        state = "kept" if rec.kept else f"rejected ({rec.reason}: {rec.detail})"
        progress.write(f"start {rec.start:3d} {names[rec.action]:>4}: change {change}  restored within {hyst:.3f}°  "
                       f"{state}")
        progress(len(policy.records), len(policy.plan.probes))

    rt_box: list = []
    if logp is not None:
        from ..io.mcap import EpisodeLogger  # imported now, not inside the first decision (its deadline)

    def begin(policy):
        """First decision: the plan is known; open the log (the old probes first, then replace the old log)."""
        done = logged_probes(old, policy.plan) if old is not None else []
        if logp is not None:
            part = logp.with_name(logp.name + ".part")
            lg = EpisodeLogger(part, cfg, np.zeros(cfg.n_axes), source="hand calibrate", hand=hand.raw,
                               config_file=str(args.config), calibration=policy.plan.signature(),
                               resumed=len(done), restore_tol=args.restore_tol)
            for r in done:
                lg.write("/postgrasp/probe", r.as_message())
            lg.flush()
            os.replace(part, logp)
            policy.logger = lg
            rt_box[0].logger = lg
        print(f"# {hand.name}: {len(policy.plan.probes)} probes from {args.starts} start states, "
              f"{len(done)} in the log" + (f" ({logp})" if logp is not None else ""), flush=True)
        progress(len(done), len(policy.plan.probes))
        return done

    policy = ProbePolicy(cfg, args.starts, args.walk, args.seed, home=home, begin=begin,
                         restore_tol=args.restore_tol, on_probe=show, probe_start=args.probe_start)
    rt = Runtime(hand, backend, source, target=np.zeros(cfg.n_axes), policy=policy, moves=policy.moves,
                 rules=StopRules(None, 10**6, infeasible=True))
    rt_box.append(rt)
    policy.faults = rt.faults
    try:
        res = rt.run()  # a taken pose port is a ConfigError here, before the bus is touched
    finally:
        progress.close()
    if not policy.complete:
        print(f"postgrasp hand calibrate: {res.reason}: {res.message}{_log_tail(policy, logp, old)}", file=sys.stderr,
              flush=True)
        return res.exit_code if res.exit_code != 1 else 3
    cal = HandCalibration(policy.plan, policy.records,
                          seconds=sum(s.timings.get("step", 0.0) / 1000 for s in res.records if s.timings))
    result = cal.result
    print(f"# {len(policy.new)} probes now, {len(policy.records) - len(policy.new)} from the log")
    print(result.markdown(cfg.effects.mu, reference_name="config"))
    sys.stdout.write(cal.summary())
    warn = result.warning(np.any(cfg.actions.increments != 0, axis=1))
    if warn is not None:
        print(f"# {warn}")
    write_atomic(out, config_text(result, with_online_prior(args, result, result.to_config(cfg)), command))
    print(f"wrote {out}")
    print(_where_it_ended(policy, args.restore_tol))
    return 0


def _log_tail(policy, logp, old) -> str:
    """What a stopped calibration's line says of its log: only a log that exists (nothing if none was written)."""
    if policy.logger is not None:
        return (f"; {len(policy.records)} of {len(policy.plan.probes)} probes in {logp}: rerun the same command "
                "to resume")
    if old is not None:
        return f"; {logp} is as it was ({len(old.probes)} probes): rerun the same command to resume"
    return "; no log written" if logp is not None else ""


def _where_it_ended(policy, tol: float) -> str:
    """The line on where the object ended: back where it started, or not (then grasp it again before run)."""
    def fmt(v) -> str:
        return "[" + ", ".join(f"{x:.2f}" for x in v) + "]"

    end = fmt(policy.end_pose)
    if policy.start_pose is None:
        return (f"# back at the grasp references, the object at {end}° (its pose at the grasp when the "
                "calibration started is unknown: check it before postgrasp run)")
    start = fmt(policy.start_pose)
    if policy.drift <= tol:
        return (f"# back at the grasp references, the object at {end}°, within {policy.drift:.2f}° of its start "
                f"{start}°")
    return (f"# back at the grasp references, but the object is at {end}°, {policy.drift:.1f}° from its start "
            f"{start}° (more than --restore-tol {tol:g}°): grasp it again before postgrasp run "
            "(the table twin: restart it, its pose is the sum of every motion)")
