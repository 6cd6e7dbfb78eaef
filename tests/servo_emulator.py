"""Test helpers around the servo emulator, which lives in the package (``postgrasp.hardware.emulator``).

``ServoEmulator`` and the protocol helpers are re-exported from :mod:`postgrasp.hardware.emulator`,
``Rig`` is :class:`postgrasp.twin.Twin` (emulator + plant + UDP pose stream, synchronous by
default).  What stays here is for tests only: the example hand config pointed at an emulator, a free
UDP port, a small TOML writer and the hang guard.

Run standalone (``python tests/servo_emulator.py --ids 1 2 3 4 5``, or ``--hand hand.toml --udp-port
9870`` for the whole rig) it prints the port path and serves until its stdin closes (the benchmarks
use it so); ``postgrasp twin`` is the user's twin, serving until SIGINT/SIGTERM.
"""

from __future__ import annotations

import os

from postgrasp.hardware import emulator as _emulator
from postgrasp.hardware.emulator import ServoEmulator, start_positions
from postgrasp.twin import Twin as Rig

# everything of the emulator module (protocol helpers, control-table addresses) under its old name
globals().update({k: v for k, v in vars(_emulator).items() if not k.startswith("__")})

# ----------------------------------------------------------------------------- test helpers

EXAMPLE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples", "hand-emulated.toml")


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def example_hand_dict(serial_port: str, udp_port: int, **sections) -> dict:
    """The example hand config as a dict, pointed at an emulator and a UDP port.

    ``sections`` update sections key by key, e.g. ``safety={"watchdog_ms": 200}``.
    Tests default to an 8 ms latency timer (reply timeout ~18 ms): fast, with room for a loaded machine.
    """
    import tomllib

    with open(EXAMPLE, "rb") as fh:
        data = tomllib.load(fh)
    data["motors"]["port"] = serial_port
    data["motors"]["latency_timer_ms"] = 8.0
    data["pose_source"]["port"] = udp_port
    for name, values in sections.items():
        data.setdefault(name, {}).update(values)
    return data


def toml_dumps(data: dict) -> str:
    """Enough TOML for hand configs: tables of scalars and lists, arrays of tables, sub-tables."""

    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    out: list[str] = []

    def table(prefix: str, d: dict):
        def nested(v):
            return isinstance(v, dict) or (isinstance(v, list) and bool(v) and isinstance(v[0], dict))

        scalars = {k: v for k, v in d.items() if not nested(v)}
        if prefix:
            out.append(f"[{prefix}]")
        for k, v in scalars.items():
            out.append(f"{k} = {val(v)}")
        out.append("")
        for k, v in d.items():
            if isinstance(v, dict):
                table(f"{prefix}.{k}" if prefix else k, v)
            elif isinstance(v, list) and v and isinstance(v[0], dict):
                for item in v:
                    out.append(f"[[{prefix}.{k}]]" if prefix else f"[[{k}]]")
                    for kk, vv in item.items():
                        out.append(f"{kk} = {val(vv)}")
                    out.append("")

    table("", data)
    return "\n".join(out) + "\n"


def main(argv=None) -> None:  # pragma: no cover - used by benchmarks and by hand
    """Serve an emulated chain (and, with ``--hand``, the closed-loop rig) from its own process.

    Prints the serial port path on stdout, then serves until stdin closes or the process is killed.
    """
    import argparse
    import sys

    ap = argparse.ArgumentParser(description="Dynamixel Protocol 2.0 servo emulator on a pseudo-terminal")
    ap.add_argument("--ids", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--position", type=int, default=1536, help="initial position of every servo, ticks")
    ap.add_argument("--hand", metavar="TOML", help="a hand config: start at its initial references and run the rig")
    ap.add_argument("--udp-port", type=int, help="with --hand: stream the plant's pose to this port on 127.0.0.1")
    ap.add_argument("--seed", type=int, default=0, help="with --hand: plant seed")
    ap.add_argument("--speed", type=float, default=20000.0, help="servo speed, ticks/s")
    ap.add_argument("--period", type=float, default=0.01, help="with --hand: pose stream period, s")
    args = ap.parse_args(argv)
    rig = None
    if args.hand:
        import tomllib

        from postgrasp.hardware.config import hand_config_from_dict
        from postgrasp.plants import TablePlant

        with open(args.hand, "rb") as fh:
            data = tomllib.load(fh)
        hand = hand_config_from_dict(data, base=os.path.dirname(os.path.abspath(args.hand)))
        emu = ServoEmulator([s.id for s in hand.servos], start_positions(hand), speed_ticks_s=args.speed,
                            baudrate=hand.motors.baudrate).start()
        rig = Rig(hand, emu, TablePlant(hand.planner, seed=args.seed), args.udp_port or hand.pose_source.port,
                  period_s=args.period).start()
    else:
        emu = ServoEmulator(args.ids, {i: args.position for i in args.ids}, speed_ticks_s=args.speed).start()
    print(emu.port, flush=True)
    try:
        sys.stdin.read()  # until the parent closes our stdin (or kills us)
    except KeyboardInterrupt:
        pass
    if rig is not None:
        rig.stop()
    emu.stop()


if __name__ == "__main__":  # pragma: no cover
    main()


def _hang_guard_fixture():
    import signal

    import pytest

    @pytest.fixture(autouse=True)
    def hang_guard():
        """Fail (never hang) a test that runs longer than 90 s: SIGALRM raises in the main thread."""

        def expire(signum, frame):
            raise TimeoutError("test exceeded 90 s (hang guard in tests/servo_emulator.py)")

        old = signal.signal(signal.SIGALRM, expire)
        signal.alarm(90)
        try:
            yield
        finally:
            signal.alarm(0)
            signal.signal(signal.SIGALRM, old)

    return hang_guard


try:  # importing ``hang_guard`` into a test module makes it autouse there
    hang_guard = _hang_guard_fixture()
except ImportError:  # pragma: no cover - standalone use without pytest
    pass


class TwinProcess:
    """``postgrasp twin`` in its own process, for tests: started on a hand config dict, stopped by SIGTERM.

    ``hand_path`` is the hand config pointed at the twin's pty (write it, then run commands on it).
    """

    def __init__(self, folder, hand: dict, *args: str, timeout: float = 60.0):
        import json
        import subprocess
        import sys
        import time

        self.folder = folder
        self.hand = hand
        src = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src")
        env = dict(os.environ, PYTHONPATH=src + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self.hand_path = os.path.join(str(folder), "hand.toml")
        with open(self.hand_path, "w") as fh:
            fh.write(toml_dumps(hand))
        self.proc = subprocess.Popen([sys.executable, "-m", "postgrasp", "twin", "--hand", self.hand_path, *args],
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, env=env)
        line = self.proc.stdout.readline()
        if not line:
            err = self.proc.stderr.read()
            raise RuntimeError(f"the twin did not start: {err}")
        self.info = json.loads(line)
        self.port = self.info["port"]
        hand = {**hand, "motors": {**hand["motors"], "port": self.port}}
        self.hand = hand
        with open(self.hand_path, "w") as fh:
            fh.write(toml_dumps(hand))
        self.t0 = time.monotonic()

    def stop(self, sig=None) -> int:
        import signal

        if self.proc.poll() is None:
            self.proc.send_signal(sig or signal.SIGTERM)
        try:
            return self.proc.wait(timeout=10)
        except Exception:
            self.proc.kill()
            return self.proc.wait()

    def __enter__(self) -> "TwinProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
