"""``postgrasp hand calibrate`` on a twin (a real ``postgrasp twin`` subprocess over a pty, real UDP).

The bars: on the table twin whose true table differs from the config's (noise 0.1°), 10 starts recover
every entry within 0.15°, and ``run`` with the result converges on every target tried; a calibration
stopped mid-way and rerun resumes from its log and probes nothing twice.  Also: the dry run moves
nothing, bad input is one line and exit 2 with nothing moved and nothing written.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dynamixel_sdk")
pytest.importorskip("mcap")

from servo_emulator import (  # noqa: E402
    Rig,
    ServoEmulator,
    TwinProcess,
    example_hand_dict,
    free_udp_port,
    hang_guard,  # noqa: F401 (autouse)
    start_positions,
    toml_dumps,
)

from postgrasp.cli import main  # noqa: E402
from postgrasp.hardware.config import hand_config_from_dict  # noqa: E402
from postgrasp.io.config import load_config  # noqa: E402
from postgrasp.io.mcap import read_log  # noqa: E402
from postgrasp.plants import TablePlant  # noqa: E402
from postgrasp.problem import PlantSpec  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TRUTH = ROOT / "examples" / "twin-table-truth.toml"


def cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "postgrasp", *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def twin(tmp_path):
    """The table twin with its own true table, on the example hand."""
    with TwinProcess(tmp_path, example_hand_dict("/dev/null", free_udp_port()), "--config", str(TRUTH)) as t:
        yield t


@pytest.mark.slow
def test_ten_starts_recover_the_true_table_and_run_converges_with_it(tmp_path, twin):
    out, log = tmp_path / "table.toml", tmp_path / "calib.mcap"
    r = cli("hand", "calibrate", "--config", twin.hand_path, "--starts", "10", "--out", str(out), "--log", str(log),
            "--quiet", "--online-prior")
    assert r.returncode == 0, r.stderr
    truth = np.array(load_config(TRUTH).plant.options["effects"])
    cfg = load_config(out)
    err = np.abs(cfg.effects.mu - truth)
    assert err.max() <= 0.15, (err.max(), np.round(cfg.effects.mu, 3).tolist())
    assert not np.allclose(load_config(TRUTH).effects.mu, truth)  # the config's table is not the truth
    text = out.read_text()
    assert "95% confidence interval" in text and "kept 10/10" in text and "--online-prior" in text.splitlines()[0]
    P = cfg.online.prior_cov  # the learners' prior from the spread (the twin's noise)
    assert P[0, 0] == 0.0 and np.all(np.diag(P)[1:] >= cfg.online.noise_sd**2 - 1e-12)
    assert np.allclose(P, np.diag(np.diag(P))) and np.diag(P).max() < 0.5
    assert re.search(r"# probes kept 1[01]\d/110; rejected: ", r.stdout)
    lg = read_log(log)
    assert lg.complete and len(lg.probes) == 110 and lg.meta["calibration"]["starts"] == 10
    # back at the grasp references, but the table plant's object is not back (its pose is the sum of every
    # motion, and the truth's opposite actions are not exact opposites): said, with what to do
    last = r.stdout.strip().splitlines()[-1]
    assert last.startswith("# back at the grasp references, but the object is at ") and last.endswith(
        "grasp it again before postgrasp run (the table twin: restart it, its pose is the sum of every motion)"), last
    assert "back at the grasp references; the object at " in lg.stop["message"]
    # run with the calibrated table ([planner] file = "table.toml") from a fresh grasp: the table plant's pose
    # is a random walk of its noise, so after the ~800 moves of the calibration it has drifted by degrees
    twin.stop()
    fresh = tmp_path / "run"
    fresh.mkdir()
    hand = dict(twin.hand, planner={"file": str(out)})
    with TwinProcess(fresh, hand, "--config", str(TRUTH)) as again:
        for target, online in ((["15", "-8"], []), (["-10", "8"], []), (["10", "5"], ["--online"])):
            r = cli("run", "--config", again.hand_path, "--target", *target, "--quiet", *online)
            assert r.returncode == 0 and "success" in r.stdout, (target, r.stdout, r.stderr)


def _wait_probes(log: Path, n: int, proc, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None:
        if log.exists():
            try:
                if len(read_log(log).probes) >= n:
                    return
            except Exception:
                pass
        time.sleep(0.2)
    raise AssertionError(f"no {n} probes in {log}")


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGKILL, -9)])
def test_stopped_mid_way_it_resumes_and_probes_nothing_twice(tmp_path, twin, sig, code):
    out, log = tmp_path / "table.toml", tmp_path / "calib.mcap"
    args = ["hand", "calibrate", "--config", twin.hand_path, "--starts", "4", "--out", str(out), "--log", str(log),
            "--quiet"]
    p = subprocess.Popen([sys.executable, "-m", "postgrasp", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    _wait_probes(log, 12, p)
    p.send_signal(sig)
    _, err = p.communicate(timeout=30)
    assert p.returncode == code, err
    assert not out.exists()  # nothing half-written
    held = len(read_log(log).probes)
    assert 12 <= held < 44
    if sig == signal.SIGINT:
        assert f"{held} of 44 probes in {log}: rerun the same command to resume" in err
    r = cli(*args)
    assert r.returncode == 0, r.stderr
    assert f"# {44 - held} probes now, {held} from the log" in r.stdout
    keys = [(m["start"], m["action"]) for m in read_log(log).probes]
    assert len(keys) == 44 and len(set(keys)) == 44  # every probe once
    # where it ended is against the grasp's pose when the calibration first started (the log's first probe)
    first = read_log(log).probes[0]["before"]
    start = "[" + ", ".join(f"{x:.2f}" for x in first) + "]"
    assert f"of its start {start}°" in r.stdout or f"from its start {start}°" in r.stdout, r.stdout[-500:]
    assert load_config(out).effects.mu.shape == (11, 2)


# ----------------------------------------------------------------------------- in-process bus: nothing moves


@pytest.fixture
def bench(tmp_path):
    """An emulator and a synchronous rig in this process (its goal and torque logs are visible)."""
    udp = free_udp_port()
    emu = ServoEmulator([1, 2, 3, 4, 5])
    data = example_hand_dict(emu.port, udp)
    hand = hand_config_from_dict(data)
    emu.place(start_positions(hand))
    emu.start()
    rig = Rig(hand, emu, TablePlant(hand.planner, seed=1), udp).start()
    path = tmp_path / "hand.toml"
    path.write_text(toml_dumps(data))
    yield emu, path, data, udp
    rig.stop()
    emu.stop()


def test_dry_run_lists_the_plan_and_moves_nothing(bench, capsys):
    emu, path, _, _ = bench
    assert main(["hand", "calibrate", "--config", str(path), "--starts", "3", "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "3 start states (walks of 4, seed 0) from the grasp [45, 45, 45, 45, 45]°; 33 probes" in text
    assert "start   0: walk (the grasp)" in text and "probe a0 a1 a2 a3 a4 a5 a6 a7 a8 a9 a10" in text
    assert emu.goal_log == [] and emu.torque_log == []


def test_bad_input_is_one_line_exit_2_nothing_moves_nothing_written(bench, tmp_path, capsys):
    emu, path, data, udp = bench
    out, log = tmp_path / "t.toml", tmp_path / "c.mcap"
    base = ["hand", "calibrate", "--config", str(path), "--out", str(out)]

    def refused(args, needle):
        capsys.readouterr()
        assert main(args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err
        assert emu.goal_log == [] and emu.torque_log == [] and not out.exists()

    refused(base + ["--starts", "0"], "--starts = 0: must be >= 1")
    refused(["hand", "calibrate", "--config", str(path)], "--out")
    refused(base + ["--restore-tol", "0"], "--restore-tol")
    # the planner's motor range outside what the servos allow (the "target range outside the motors")
    from postgrasp.io.config import dump_config
    from postgrasp.presets import preset

    (tmp_path / "wide.toml").write_text(dump_config(preset("paper-2d")).replace("upper = 90.0", "upper = 120.0"))
    bad = dict(data, planner={"file": str(tmp_path / "wide.toml")})
    p2 = tmp_path / "bad.toml"
    p2.write_text(toml_dumps(bad))
    rx = emu.counts["rx"]
    refused(["hand", "calibrate", "--config", str(p2), "--out", str(out)], "planner.motors.upper = 120.0")
    assert emu.counts["rx"] == rx  # not one byte to the bus
    # a log of something else is refused and left as it was
    log.write_bytes(b"")
    refused(base + ["--log", str(log)], "c.mcap")
    assert log.read_bytes() == b""
    # the pose port is taken: found before the bus is touched, and no log is written
    import socket

    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", udp))
    try:
        log.unlink()
        rx = emu.counts["rx"]
        refused(base + ["--log", str(log)], f"pose_source.port = {udp}: cannot listen")
        assert emu.counts["rx"] == rx and not log.exists()
    finally:
        taken.close()


def test_on_a_plant_that_returns_the_object_it_ends_where_it_started(tmp_path, capsys):
    """A noise-free plant with exact opposite actions: back at the grasp, the object at its start, said so."""
    udp = free_udp_port()
    emu = ServoEmulator([1, 2, 3, 4, 5])
    data = example_hand_dict(emu.port, udp)
    hand = hand_config_from_dict(data)
    emu.place(start_positions(hand))
    exact = hand.planner.replace(plant=PlantSpec(kind="table", effect_error=0.0, noise_sd=0.0))
    emu.start()
    rig = Rig(hand, emu, TablePlant(exact, seed=1), udp).start()
    try:
        path = tmp_path / "hand.toml"
        path.write_text(toml_dumps(data))
        out = tmp_path / "t.toml"
        assert main(["hand", "calibrate", "--config", str(path), "--starts", "2", "--out", str(out), "--quiet"]) == 0
    finally:
        rig.stop()
        emu.stop()
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last == "# back at the grasp references, the object at [0.00, 0.00]°, within 0.00° of its start [0.00, 0.00]°"
    assert [s.ticks_to_deg(emu.goals()[s.id]) for s in hand.servos] == pytest.approx([45.0] * 5)


def test_without_hardware_it_names_no_log_it_did_not_write(tmp_path):
    data = example_hand_dict(str(tmp_path / "no-such-port"), free_udp_port())
    (tmp_path / "hand.toml").write_text(toml_dumps(data))
    log = tmp_path / "c.mcap"
    r = cli("hand", "calibrate", "--config", str(tmp_path / "hand.toml"), "--out", str(tmp_path / "t.toml"),
            "--log", str(log))
    assert r.returncode == 3 and not log.exists() and not (tmp_path / "t.toml").exists()
    line = r.stderr.strip().splitlines()[-1]
    assert "no-such-port" in line and line.endswith("; no log written") and "c.mcap" not in line, r.stderr


# ----------------------------------------------------------------------------- the MuJoCo hand: probe history


def _samples(log_path, starts, A=11, D=2):
    out = np.full((starts, A, D), np.nan)
    for m in read_log(log_path).probes:
        out[m["start"], m["action"]] = m["change"]
    return out


@pytest.mark.slow
def test_on_the_mujoco_hand_every_probe_walked_to_its_start_matches_the_offline_probes(tmp_path, capsys):
    """The MuJoCo hand has friction hysteresis: a probe that follows another probe and its reversal measures
    another effect than one from the start its walk reaches.  With --probe-start walk (the default) the probes
    from walked starts come within a few hundredths of postgrasp calibrate's (the simulator's snapshots; the
    grasp the hand walks from has its own history); with restore the thumb–index rotation probes are off by
    about half a degree.  Noise-free plant, the real runtime on the plant
    backend (bit-identical to the twin over the servos, docs/hardware.md)."""
    pytest.importorskip("mujoco")
    from postgrasp.calibration import calibrate
    from postgrasp.plants import make_plant

    quiet = tmp_path / "quiet.toml"
    quiet.write_text((ROOT / "examples" / "mujoco-v2-2d.toml").read_text().replace("noise_sd = 0.1", "noise_sd = 0.0"))
    cfg = load_config(quiet)
    data = example_hand_dict("/dev/null", free_udp_port())
    data["motors"]["backend"] = "plant"
    data["pose_source"] = {"kind": "plant"}
    data["planner"] = {"file": str(quiet)}
    hand = tmp_path / "hand.toml"
    hand.write_text(toml_dumps(data))
    starts = 4
    off = calibrate(make_plant(cfg, seed=0), cfg, starts=starts, seed=0).samples
    err = {}
    for mode in ("walk", "restore"):
        log = tmp_path / f"{mode}.mcap"
        assert main(["hand", "calibrate", "--config", str(hand), "--starts", str(starts), "--probe-start", mode,
                     "--quiet", "--out", str(tmp_path / f"{mode}.toml"), "--log", str(log)]) == 0
        assert read_log(log).meta["calibration"]["probe_start"] == mode
        err[mode] = np.abs(_samples(log, starts) - off)[2:]  # starts 2, 3: walked away from the grasp
    capsys.readouterr()
    # measured: walk median 0.008°, max 0.15°; restore median 0.030°, max 0.59°
    assert np.nanmedian(err["walk"]) < 0.02 and np.nanmax(err["walk"]) < 0.25, np.round(err["walk"], 3)
    assert np.nanmedian(err["restore"]) > 2 * np.nanmedian(err["walk"]) and np.nanmax(err["restore"]) > 0.4
    # a log of one mode does not resume the other
    assert main(["hand", "calibrate", "--config", str(hand), "--starts", str(starts), "--out", str(tmp_path / "x.toml"),
                 "--log", str(tmp_path / "walk.mcap"), "--probe-start", "restore"]) == 2
    assert "probe_start = 'walk', not 'restore'" in capsys.readouterr().err
