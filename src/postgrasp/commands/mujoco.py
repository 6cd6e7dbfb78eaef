"""Commands for the MuJoCo hand and for calibration on any plant.

``postgrasp model export FILE``   write the hand's MJCF (opens in MuJoCo's viewer)
``postgrasp calibrate``           identify the effect table from a plant, write a config
``postgrasp render``              a PNG of the grasp (offscreen: EGL, else OSMesa)
``postgrasp reach``               closed-loop study over targets on a plant: the reach map

MuJoCo is imported only inside the command functions.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..cliutil import Progress, check_output_path, write_atomic
from ..errors import ConfigError, PlantError

EXAMPLES = {
    "model": """examples:
  postgrasp model export hand.xml                       # default hand, settled grasp as keyframe
  postgrasp model export hand.xml --config examples/mujoco-2d.toml
  python -m mujoco.viewer --mjcf=hand.xml               # then load keyframe 'grasp'
  postgrasp model check                                 # drift at constant references, payload held
""",
    "calibrate": """examples:
  postgrasp calibrate --plant mujoco --starts 20 --out table.toml
  postgrasp calibrate --config examples/mujoco-2d.toml --starts 20 --out examples/mujoco-2d-calibrated.toml
  postgrasp calibrate --plant table --preset paper-2d --starts 50 --out table-plant.toml
""",
    "render": """examples:
  postgrasp render --out grasp.png
  postgrasp render --config examples/mujoco-2d.toml --actions a1 a1 a7 --out after.png
""",
    "reach": """examples:
  postgrasp reach --config examples/mujoco-2d-calibrated.toml --target 4 -1 --target -4 1 --trials 10
  postgrasp reach --config examples/mujoco-tilt-calibrated.toml --grid -12 12 2 --trials 1 --out reach.json
""",
}


def register(sub, parser_class, formatter_class) -> None:
    """Add ``model``, ``calibrate``, ``render`` and ``reach`` to the CLI."""
    m = sub.add_parser(
        "model",
        help="the MuJoCo hand model: export its MJCF, or check its grasp",
        description="Write the MuJoCo hand (from a config's [plant.options], or the defaults) as MJCF, or "
        "measure its grasp: forces, drift at constant references, payload margin.",
        epilog=EXAMPLES["model"],
        formatter_class=formatter_class,
    )
    msub = m.add_subparsers(dest="model_action", metavar="ACTION", parser_class=parser_class)
    me = msub.add_parser("export", help="write the MJCF file", epilog=EXAMPLES["model"], formatter_class=formatter_class)
    me.add_argument("file", help="output .xml")
    _source(me, required=False)
    me.add_argument("--no-keyframe", action="store_true", help="do not settle the grasp to store it as keyframe 'grasp'")
    me.set_defaults(func=cmd_model_export)
    mc = msub.add_parser("check", help="measure the grasp: forces, drift at constant references, payload margin",
                         epilog=EXAMPLES["model"], formatter_class=formatter_class)
    _source(mc, required=False)
    mc.add_argument("--seconds", type=float, default=2.0, metavar="S", help="hold time for the drift (default 2)")
    mc.add_argument("--payload", type=float, default=1.25, metavar="X", help="payload factor for the hold test (default 1.25)")
    mc.set_defaults(func=cmd_model_check)
    m.set_defaults(func=cmd_model_export)

    c = sub.add_parser(
        "calibrate",
        help="identify the action-effect table from a plant and write a config",
        description="Probe each action from N start states of the plant (random walks from the reset grasp), "
        "fit the effect table with the per-action median, print it with its spread and grasp-kept counts, "
        "and write the config with the identified table.",
        epilog=EXAMPLES["calibrate"],
        formatter_class=formatter_class,
    )
    _source(c, required=False)
    c.add_argument("--plant", metavar="KIND", help="plant kind (table, mujoco); overrides the config's")
    c.add_argument("--starts", type=int, default=20, metavar="N", help="start states (default 20)")
    c.add_argument("--walk", type=int, default=4, metavar="W", help="random-walk length to each start (default 4)")
    c.add_argument("--seed", type=int, default=0, metavar="S", help="seed (default 0)")
    c.add_argument("--out", metavar="TOML", help="write the calibrated config")
    c.add_argument("--grasp-floor", type=float, metavar="G",
                   help="also write [grasp] closure floors from the identified grasp-margin effects so that "
                   "P_stab keeps the predicted margin above G (plants that report a margin)")
    c.add_argument("--floor-relative", type=float, default=0.2, metavar="R",
                   help="floor only the motors whose margin sensitivity is at least R times the largest (default 0.2)")
    c.add_argument("--margin-min", type=float, metavar="G",
                   help="also write a predictive grasp margin ([grasp] margin_effect = the identified per-action "
                   "margin changes) so that P_stab keeps the predicted margin above G (plants that report a margin)")
    c.add_argument("--margin-key", default="margin", metavar="KEY",
                   help="the observation entry holding the margin(s), e.g. normal_force for per-finger forces "
                   "(default margin)")
    c.add_argument("--margin-scale", type=float, default=0.25, metavar="S",
                   help="margin shortfall that costs as much as one step below a closure floor (default 0.25)")
    c.add_argument("--json", metavar="JSON", help="write the calibration statistics")
    c.add_argument("--quiet", action="store_true", help="no progress on stderr")
    c.set_defaults(func=cmd_calibrate)

    r = sub.add_parser(
        "render",
        help="write a PNG of the MuJoCo hand's grasp (offscreen)",
        description="Render the grasp offscreen (MUJOCO_GL=egl, falling back to osmesa) after optional actions.",
        epilog=EXAMPLES["render"],
        formatter_class=formatter_class,
    )
    _source(r, required=False)
    r.add_argument("--out", required=True, metavar="PNG", help="output .png")
    r.add_argument("--actions", nargs="*", default=[], metavar="A", help="action names or indices to apply first")
    r.add_argument("--camera", default="both", choices=("front", "side", "both"), help="camera (default both)")
    r.add_argument("--size", type=int, nargs=2, default=(480, 640), metavar=("H", "W"), help="image size per camera")
    r.set_defaults(func=cmd_render)

    s = sub.add_parser(
        "reach",
        help="closed-loop study over targets on a plant (the reach map)",
        description="Run the planner in closed loop on the config's plant for each target, several trials "
        "each (observation noise from the config), and classify each failure: out of reach, slip "
        "(grasp lost or palm contact), limit cycle.",
        epilog=EXAMPLES["reach"],
        formatter_class=formatter_class,
    )
    _source(s, required=False)
    s.add_argument("--target", type=float, nargs="+", action="append", metavar="DEG", help="a target (repeatable)")
    s.add_argument("--grid", type=float, nargs=3, metavar=("LO", "HI", "STEP"), help="targets on a grid (each axis)")
    s.add_argument("--trials", type=int, default=10, metavar="N", help="trials per target (default 10)")
    s.add_argument("--seed", type=int, default=0, metavar="S", help="root seed (default 0)")
    s.add_argument("--plant", metavar="KIND", help="override the config's plant kind")
    s.add_argument("--out", metavar="JSON", help="write the results")
    s.add_argument("--plot", metavar="PNG", help="write the reach map (targets coloured by outcome)")
    s.add_argument("--load", metavar="JSON", help="summarise (and --plot) a results file of an earlier run instead of running")
    s.add_argument("--quiet", action="store_true", help="no progress on stderr")
    s.set_defaults(func=cmd_reach)


def _source(p, required: bool) -> None:
    g = p.add_mutually_exclusive_group(required=required)
    g.add_argument("--config", metavar="FILE", help="a TOML config")
    g.add_argument("--preset", metavar="NAME", help="paper-2d or paper-tilt (default paper-2d)")


def _load(args, kind: str | None = None):
    from ..io.config import load_config
    from ..presets import preset
    from ..problem import PlantSpec

    cfg = load_config(args.config) if getattr(args, "config", None) else preset(getattr(args, "preset", None) or "paper-2d")
    kind = kind or getattr(args, "plant", None)
    if kind is not None and kind != cfg.plant.kind:
        try:
            opts = cfg.plant.options if kind == cfg.plant.kind else {}
            cfg = cfg.replace(plant=PlantSpec(kind=kind, effect_error=cfg.plant.effect_error, noise_sd=cfg.plant.noise_sd, options=opts))
        except ConfigError as exc:
            raise ConfigError("--plant", exc.value, exc.reason) from None
    return cfg


def _hand_params(cfg):
    from ..plants.mujoco.model import HandParams

    if cfg.plant.kind != "mujoco":
        return HandParams()
    return HandParams.from_options(cfg.plant.options)


# ----------------------------------------------------------------------------- model export


def cmd_model_export(args) -> int:
    if getattr(args, "model_action", None) != "export":
        raise ConfigError("model", getattr(args, "model_action", None), "needs an action: export or check")
    out = check_output_path("file", args.file, ".xml")
    cfg = _load(args, kind="mujoco")
    params = _hand_params(cfg)
    from ..plants.mujoco.model import build_mjcf

    refs = cfg.motors.initial
    if args.no_keyframe:
        xml = build_mjcf(params, refs)
    else:
        from ..plants.mujoco.plant import MujocoPlant

        plant = MujocoPlant.from_config(cfg, seed=0)
        plant.reset()
        xml = build_mjcf(params, refs, key_qpos=plant.grasp_qpos())
    import mujoco  # check that it loads

    mujoco.MjModel.from_xml_string(xml)
    write_atomic(out, xml)
    print(f"wrote {out} ({len(xml.splitlines())} lines); view: python -m mujoco.viewer --mjcf={out}")
    return 0


#: Action sequences (indices into the paper's action set) to states away from the reference grasp.
CHECK_STATES = ((), (1, 1, 7), (2, 2, 2), (5, 5, 5), (9, 9), (4, 4, 4, 4))
#: Payload factors tried for the largest payload held.
PAYLOADS = (1.25, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0)


def cmd_model_check(args) -> int:
    from ..plants.mujoco.plant import MujocoPlant

    if getattr(args, "model_action", None) != "check":
        raise ConfigError("model", getattr(args, "model_action", None), "needs an action: export or check")
    if not 0 < args.seconds <= 60:
        raise ConfigError("--seconds", args.seconds, "must be in (0, 60]")
    if not args.payload > 0:
        raise ConfigError("--payload", args.payload, "must be > 0")
    cfg = _load(args, kind="mujoco")
    plant = MujocoPlant.from_config(cfg.replace(plant=replace(cfg.plant, noise_sd=0.0)), seed=0)
    obs = plant.reset()
    i = obs.info
    names = cfg.actions.names
    print(f"# grasp at references {obs.motors.tolist()}: finger normal forces {np.round(i['normal_force'], 3).tolist()} N, "
          f"tensions {np.round(i['tension'], 2).tolist()} N, margin {i['margin']:.2f}, palm contact {i['palm_contact']}")
    print(f"| state (actions from the grasp) | pose (tilt, rotation, twist) | drift in {args.seconds:g} s | "
          f"drift in {args.seconds:g} s at {args.payload:g}x payload | sag at {args.payload:g}x | largest payload held |")
    print("|---|---|---|---|---|---|")
    worst = 0.0
    for seq in CHECK_STATES:
        obs = plant.reset()
        for a in seq:
            obs = plant.apply(a)
        start = plant.save_state()
        a0 = obs.info["angles"]
        drift = float(np.max(np.abs(plant.hold(args.seconds).info["angles"] - a0)))
        plant.restore_state(start)
        plant.set_payload(args.payload)
        sagged = plant.hold(1.0).info["angles"]
        pdrift = float(np.max(np.abs(plant.hold(args.seconds).info["angles"] - sagged)))
        held = 1.0
        for x in PAYLOADS:
            plant.restore_state(start)
            plant.set_payload(x)
            try:
                plant.hold(0.5)
                o = plant.apply(0)
                if o.info["palm_contact"]:
                    break
            except PlantError:
                break
            held = x
        plant.set_payload(1.0)
        worst = max(worst, drift)
        label = " ".join(names[a] for a in seq) or "reference grasp"
        print(f"| {label} | {np.round(a0, 2).tolist()} | {drift:.4f}° | {pdrift:.4f}° | "
              f"{float(np.max(np.abs(sagged - a0))):.2f}° | {held:g}x |")
    print(f"# largest drift at constant references over {args.seconds:g} s: {worst:.4f}°")
    return 0


# ----------------------------------------------------------------------------- calibrate


def cmd_calibrate(args) -> int:
    from ..calibration import calibrate
    from ..io.config import dump_config
    from ..plants import make_plant

    out = check_output_path("--out", args.out, ".toml")
    js = check_output_path("--json", args.json, ".json")
    if args.starts < 1:
        raise ConfigError("--starts", args.starts, "must be >= 1")
    if args.walk < 0:
        raise ConfigError("--walk", args.walk, "must be >= 0")
    if args.seed < 0:
        raise ConfigError("--seed", args.seed, "must be >= 0")
    if args.margin_scale <= 0:
        raise ConfigError("--margin-scale", args.margin_scale, "must be > 0")
    cfg = _load(args)
    plant = make_plant(cfg, seed=args.seed)
    res = calibrate(plant, cfg, starts=args.starts, walk=args.walk, seed=args.seed,
                    progress=_StartProgress("calibrate", not args.quiet), margin_key=args.margin_key)
    new = res.to_config(cfg)
    if args.grasp_floor is not None:
        try:
            floor = res.grasp_floor(cfg, args.grasp_floor, relative=args.floor_relative)
        except ConfigError as exc:
            raise ConfigError("--grasp-floor", args.grasp_floor, exc.reason) from None
        new = new.replace(grasp=floor, name=f"{new.name}-floor")
        sens = res.margin_sensitivity(cfg)
        print(f"# margin at the grasp {res.margin_start[0]:.3f}; per-motor margin change per step "
              + ", ".join(f"{n} {v:+.3f}" for n, v in zip(cfg.actions.motors, sens))
              + "; floors " + ", ".join(f"{cfg.actions.motors[j]} {f:.1f}°" for j, f in zip(floor.support, floor.floor)))
    if args.margin_min is not None:
        try:
            grasp = res.margin_model(new, args.margin_min, args.margin_scale, key=args.margin_key)
        except ConfigError as exc:
            raise ConfigError("--margin-min", args.margin_min, exc.reason) from None
        new = new.replace(grasp=grasp, name=f"{new.name}-margin")
        print(f"# {args.margin_key} at the grasp (first entry) {res.margin_start[0]:.3f}; predictive P_stab keeps "
              f"the predicted {args.margin_key} above {args.margin_min:g} (scale {args.margin_scale:g})")
    print(f"# {cfg.plant.kind} plant, {args.starts} start states (walks of {args.walk}), seed {args.seed}: "
          f"{int(res.probes.sum())} probes in {res.seconds:.1f} s")
    print(res.markdown(cfg.effects.mu, reference_name="config"))
    lost = int(res.probes.sum() - res.kept.sum())
    print(f"# grasp kept in {int(res.kept.sum())}/{int(res.probes.sum())} probes ({lost} lost); "
          f"settle timeouts {int(res.timeouts.sum())}")
    if out is not None:
        text = dump_config(new)
        header = (f"# Effect table calibrated by: postgrasp calibrate --plant {cfg.plant.kind} --starts {args.starts} "
                  f"--walk {args.walk} --seed {args.seed}\n")
        write_atomic(out, header + text)
        print(f"wrote {out}")
    if js is not None:
        write_atomic(js, json.dumps(res.as_dict(), indent=2) + "\n")
    return 0


class _StartProgress(Progress):
    def __call__(self, done: int, total: int) -> None:
        if self.enabled and (done == total or done % max(1, total // 5) == 0):
            print(f"{self.label}: {done}/{total} start states, {time.perf_counter() - self.t0:.1f} s", file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- render


def _action_index(cfg, token: str) -> int:
    names = cfg.actions.names
    if token in names:
        return names.index(token)
    try:
        a = int(token)
    except ValueError:
        raise ConfigError("--actions", token, f"is not an action name ({', '.join(names)}) or index") from None
    if not 0 <= a < cfg.actions.n_actions:
        raise ConfigError("--actions", token, f"must be in 0..{cfg.actions.n_actions - 1}")
    return a


def choose_gl() -> str:
    """Pick MuJoCo's offscreen GL back-end before MuJoCo is imported: EGL if its library loads, else OSMesa.

    An explicit ``MUJOCO_GL`` in the environment is kept.
    """
    if "MUJOCO_GL" in os.environ:
        if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
            os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
        return os.environ["MUJOCO_GL"]
    import ctypes

    backend = None
    for name, libs in (("egl", ("libEGL.so.1", "libEGL.so")), ("osmesa", ("libOSMesa.so.8", "libOSMesa.so"))):
        for lib in libs:
            try:
                ctypes.CDLL(lib)
                backend = name
                break
            except OSError:
                continue
        if backend:
            break
    if backend is None:
        raise PlantError("offscreen rendering needs EGL or OSMesa: apt-get install libegl1 (or libosmesa6)")
    os.environ["MUJOCO_GL"] = backend
    os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    return backend


def render_png(plant, cameras=("front", "side"), size=(480, 640)) -> bytes:
    """A PNG (bytes) of the plant's current state, one panel per camera, rendered offscreen.

    Call :func:`choose_gl` before MuJoCo is first imported in the process.
    """
    import mujoco

    try:
        renderer = mujoco.Renderer(plant.model, int(size[0]), int(size[1]))
    except Exception as exc:  # no usable GL context
        raise PlantError(f"offscreen rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')}: {exc}") from None
    panels = []
    try:
        for cam in cameras:
            renderer.update_scene(plant.data, camera=cam)
            panels.append(renderer.render().copy())
    finally:
        renderer.close()
    img = np.concatenate(panels, axis=1)
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    plt.imsave(buf, img, format="png")
    return buf.getvalue()


def cmd_render(args) -> int:
    choose_gl()  # before MuJoCo is imported
    from ..plants.mujoco.plant import MujocoPlant

    out = check_output_path("--out", args.out, ".png")
    if min(args.size) < 16 or max(args.size) > 2048:
        raise ConfigError("--size", list(args.size), "must be between 16 and 2048 pixels")
    cfg = _load(args, kind="mujoco")
    actions = [_action_index(cfg, t) for t in args.actions]
    plant = MujocoPlant.from_config(cfg, seed=0)
    # the offscreen buffer must hold the image
    plant.model.vis.global_.offwidth = max(plant.model.vis.global_.offwidth, args.size[1])
    plant.model.vis.global_.offheight = max(plant.model.vis.global_.offheight, args.size[0])
    obs = plant.reset()
    for a in actions:
        obs = plant.apply(a)
    cams = ("front", "side") if args.camera == "both" else (args.camera,)
    png = render_png(plant, cams, args.size)
    write_atomic(out, png)
    ang = obs.info["angles"]
    print(f"wrote {out}: after {len(actions)} actions, tilt {ang[0]:+.2f}°, rotation {ang[1]:+.2f}°, twist {ang[2]:+.2f}°, "
          f"finger forces {np.round(obs.info['normal_force'], 2).tolist()} N, MUJOCO_GL={os.environ.get('MUJOCO_GL')}")
    return 0


# ----------------------------------------------------------------------------- reach study


def classify(ep, palm: bool, lost: bool) -> str:
    """Why an episode ended.

    ``success``; ``slip`` (the grasp was lost, or the object touched the palm); ``limit cycle`` (it
    came within twice the threshold of the target but then cycled without settling in:
    the last 16 actions moved the references back and forth, less than 2 steps net per motor);
    ``out of reach`` (otherwise: it never got close -- stalled or cycling at the edge of the
    reachable set).
    """
    if lost or palm:
        return "slip"
    if ep.success:
        return "success"
    acts = ep.actions[-16:]
    if acts.size >= 8 and float(np.min(ep.errors)) < 2 * ep.threshold:
        net = ep.motors[-1] - ep.motors[-acts.size - 1]
        travel = np.abs(np.diff(ep.motors[-acts.size - 1:], axis=0)).sum()
        if np.max(np.abs(net)) <= 6.0 + 1e-9 and travel >= 4 * 3.0:
            return "limit cycle"
    return "out of reach"


def run_reach(cfg, targets, trials: int, seed: int, progress=None) -> list[dict]:
    """Closed-loop trials on ``cfg``'s plant for each target; one record per trial."""
    from ..episode import run_episode
    from ..planner import Planner
    from ..plants import make_plant

    planner = Planner(cfg)
    plant = make_plant(cfg, seed=seed)
    seeds = np.random.SeedSequence(seed).spawn(len(targets) * trials)
    out = []
    total = len(targets) * trials
    for i, tgt in enumerate(targets):
        for t in range(trials):
            s = int(seeds[i * trials + t].generate_state(1)[0])
            palm = [False]
            margins: list[float] = []

            def on_step(k, plan, obs):
                palm[0] = palm[0] or bool(obs.info.get("palm_contact", False))
                if "margin" in obs.info:
                    margins.append(float(obs.info["margin"]))

            lost = None
            t0 = time.perf_counter()
            try:
                ep = run_episode(planner, plant, tgt, seed=s, on_step=on_step)
            except PlantError as exc:
                lost = str(exc)
                ep = None
            wall = time.perf_counter() - t0
            if ep is None:
                rec = {"target": list(map(float, tgt)), "trial": t, "outcome": "slip", "success": False,
                       "steps": None, "final_error": None, "detail": lost, "wall_s": round(wall, 3)}
            else:
                outcome = classify(ep, palm[0], False)
                rec = {
                    "target": list(map(float, tgt)),
                    "trial": t,
                    "outcome": outcome,
                    "success": bool(ep.success),
                    "steps": ep.steps,
                    "final_error": round(float(ep.errors[-1]), 4),
                    "min_error": round(float(ep.errors.min()), 4),
                    "final_pose": np.round(ep.poses[-1], 3).tolist(),
                    "min_margin": round(min(margins), 3) if margins else None,
                    "wall_s": round(wall, 3),
                }
            out.append(rec)
            if progress is not None:
                progress(len(out), total)
    return out


def summarize(records: list[dict]) -> list[dict]:
    """One row per target: success rate, mean steps of successes, outcomes."""
    rows: dict[tuple, dict] = {}
    for r in records:
        key = tuple(r["target"])
        row = rows.setdefault(key, {"target": list(key), "trials": 0, "success": 0, "steps": [], "errors": [], "outcomes": {}})
        row["trials"] += 1
        row["success"] += int(r["success"])
        if r["success"]:
            row["steps"].append(r["steps"])
        if r["final_error"] is not None:
            row["errors"].append(r["final_error"])
        row["outcomes"][r["outcome"]] = row["outcomes"].get(r["outcome"], 0) + 1
    out = []
    for row in rows.values():
        out.append({
            "target": row["target"],
            "trials": row["trials"],
            "success_rate": row["success"] / row["trials"],
            "mean_steps": float(np.mean(row["steps"])) if row["steps"] else None,
            "mean_final_error": float(np.mean(row["errors"])) if row["errors"] else None,
            "outcomes": row["outcomes"],
        })
    return out


OUTCOME_STYLE = {
    "success": ("o", "tab:green"),
    "out of reach": ("x", "tab:gray"),
    "limit cycle": ("s", "tab:orange"),
    "slip": ("v", "tab:red"),
}


def reach_png(doc: dict, title: str) -> bytes:
    """The reach map: each target marked by its outcome (2-D: tilt x rotation; 1-D: tilt)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    recs = doc["records"]
    D = len(recs[0]["target"])
    fig, ax = plt.subplots(figsize=(6.4, 5.2) if D == 2 else (7, 2.6), dpi=110)
    for outcome, (marker, color) in OUTCOME_STYLE.items():
        pts = [r for r in recs if r["outcome"] == outcome]
        if not pts:
            continue
        t = np.array([r["target"] for r in pts], dtype=float)
        y = t[:, 1] if D == 2 else np.zeros(len(t))
        ax.scatter(t[:, 0], y, marker=marker, color=color, s=46, label=f"{outcome} ({len(pts)})")
    ax.scatter([0], [0], marker="*", color="k", s=120, label="initial grasp")
    ax.set_xlabel("target tilt (°)")
    if D == 2:
        ax.set_ylabel("target in-plane rotation (°)")
        ax.set_aspect("equal")
    else:
        ax.set_yticks([])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def cmd_reach(args) -> int:
    from ..problem import check_pose

    out = check_output_path("--out", args.out, ".json")
    plot = check_output_path("--plot", args.plot, ".png")
    if args.trials < 1:
        raise ConfigError("--trials", args.trials, "must be >= 1")
    if args.seed < 0:
        raise ConfigError("--seed", args.seed, "must be >= 0")
    if args.load is not None:
        try:
            doc = json.loads(Path(args.load).read_text())
            recs = doc["records"]
        except (OSError, ValueError, KeyError) as exc:
            raise ConfigError("--load", args.load, f"is not a results file of postgrasp reach ({exc.__class__.__name__})") from None
        _print_reach(doc, summarize(recs))
        if plot is not None:
            write_atomic(plot, reach_png(doc, f"{doc['config']} on the {doc['plant']} plant, H = {doc['horizon']}"))
        return 0
    if not (getattr(args, "config", None) or getattr(args, "preset", None)):
        raise ConfigError("--config", None, "is required (or --load a results file)")
    cfg = _load(args)
    D = cfg.n_axes
    targets = [check_pose("--target", t, D) for t in (args.target or [])]
    if args.grid is not None:
        lo, hi, st = args.grid
        if not st > 0 or hi < lo:
            raise ConfigError("--grid", list(args.grid), "must be LO HI STEP with LO <= HI and STEP > 0")
        axis = np.arange(lo, hi + st / 2, st)
        mesh = np.meshgrid(*([axis] * D), indexing="ij")
        targets += [np.array(p) for p in np.stack([m.ravel() for m in mesh], axis=1) if np.linalg.norm(p) > 0]
    if not targets:
        raise ConfigError("--target", None, "give at least one --target or a --grid")
    t0 = time.perf_counter()
    recs = run_reach(cfg, targets, args.trials, args.seed, progress=Progress("reach", not args.quiet))
    rows = summarize(recs)
    doc = {"config": cfg.name, "plant": cfg.plant.kind, "horizon": cfg.horizon, "threshold": cfg.task.threshold,
           "noise_sd": cfg.plant.noise_sd, "axes": list(cfg.effects.axes), "trials": args.trials, "seed": args.seed,
           "seconds": round(time.perf_counter() - t0, 1), "summary": rows, "records": recs}
    _print_reach(doc, rows)
    if out is not None:
        write_atomic(out, json.dumps(doc, indent=1) + "\n")
    if plot is not None:
        write_atomic(plot, reach_png(doc, f"{cfg.name} on the {cfg.plant.kind} plant, H = {cfg.horizon}"))
    return 0


def _print_reach(doc: dict, rows: list[dict]) -> None:
    axes = doc.get("axes") or (["tilt", "rotation"] if len(rows[0]["target"]) == 2 else ["tilt"])
    print(f"# {doc['config']} on the {doc['plant']} plant: H = {doc['horizon']}, threshold {doc['threshold']:g}°, "
          f"noise {doc['noise_sd']:g}°, {doc['trials']} trials per target, seed {doc['seed']}")
    print("| target (" + ", ".join(axes) + ") | success | mean steps | mean final error | outcomes |")
    print("|---|---|---|---|---|")
    for r in rows:
        steps = "—" if r["mean_steps"] is None else f"{r['mean_steps']:.1f}"
        err = "—" if r["mean_final_error"] is None else f"{r['mean_final_error']:.2f}"
        oc = ", ".join(f"{k} {v}" for k, v in sorted(r["outcomes"].items()))
        print(f"| {[float(v) for v in r['target']]} | {100 * r['success_rate']:.0f} % | {steps} | {err} | {oc} |")
    recs = doc["records"]
    n_ok = sum(r["success"] for r in recs)
    extra = f"; {doc['seconds']} s" if "seconds" in doc else ""
    print(f"# {n_ok}/{len(recs)} trials converged ({100 * n_ok / max(1, len(recs)):.1f} %){extra}")
