"""Apply a sequence of actions to a config's plant from the reset grasp and print, after each, the pose,
the grasp margin info["margin"] and the per-finger normal forces (thumb, index, middle, ring, pinky).

    python examples/mujoco_probe.py CONFIG ACTIONS      # ACTIONS: e.g. 8x13 or 8,8,2,10x5 (action indices)
    python examples/mujoco_probe.py CONFIG ACTIONS --hold 2   # then hold the references: the pose change
                                                              # (true tilt, rotation, twist) every 0.25 s

Used by the heavy-object study of docs/mujoco.md (step 0 is the grasp itself)."""
import sys

from postgrasp.io.config import load_config
from postgrasp.plants import make_plant


def parse(text: str) -> list[int]:
    seq: list[int] = []
    for part in filter(None, text.split(",")):
        a, _, n = part.partition("x")
        seq += [int(a)] * (int(n) if n else 1)
    return seq


def main() -> None:
    args = sys.argv[1:]
    hold = 0.0
    if "--hold" in args:
        i = args.index("--hold")
        hold = float(args[i + 1])
        del args[i : i + 2]
    cfg = load_config(args[0])
    seq = parse(args[1]) if len(args) > 1 else []
    plant = make_plant(cfg, 0)
    obs = plant.reset(0)

    def show(k, a, o):
        pose = " ".join(f"{float(x):+.2f}" for x in o.pose)
        forces = " ".join(f"{float(x):.2f}" for x in o.info.get("normal_force", []))
        print(f"{k:3d} {a:>4} pose {pose}  margin {float(o.info.get('margin', float('nan'))):.3f}  forces {forces}")

    show(0, "-", obs)
    for k, a in enumerate(seq, 1):
        try:
            obs = plant.apply(a)
        except Exception as e:  # a lost grasp raises PlantError
            print(f"{k:3d} a{a}: {e}")
            return
        show(k, f"a{a}", obs)
    if hold > 0:
        a0 = plant.angles()
        for j in range(int(round(hold / 0.25))):
            plant.hold(0.25)
            d = (plant.angles() - a0) * 1000
            print(f"hold {0.25 * (j + 1):.2f} s: pose change (tilt, rotation, twist) "
                  + " ".join(f"{float(x):+.2f}" for x in d) + " millidegrees")


if __name__ == "__main__":
    main()
