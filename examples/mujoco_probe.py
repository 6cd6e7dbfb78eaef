"""Apply a sequence of actions to a config's plant from the reset grasp and print, after each, the pose,
the grasp margin info["margin"] and the per-finger normal forces (thumb, index, middle, ring, pinky).

    python examples/mujoco_probe.py CONFIG ACTIONS      # ACTIONS: e.g. 8x13 or 8,8,2,10x5 (action indices)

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
    cfg = load_config(sys.argv[1])
    seq = parse(sys.argv[2]) if len(sys.argv) > 2 else []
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


if __name__ == "__main__":
    main()
