"""Camera tracking: layout, intrinsics, board specs, the tracker on rendered frames of the MuJoCo twin
(accuracy against the physics), camera calibration on rendered ChArUco views, the CLI's bad input, the
pose source, and that the tags do not change the hand's physics.

Frames are rendered by the real CLI in a subprocess (``postgrasp render --markers`` / ``--board``); tests that need
them skip when no offscreen GL back-end (EGL or OSMesa) is installed.
"""

import itertools
import json
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

cv2 = pytest.importorskip("cv2", reason="needs opencv-python-headless (pip install 'postgrasp[vision]')")

from postgrasp.errors import ConfigError  # noqa: E402
from postgrasp.vision.camera import BoardSpec, Intrinsics  # noqa: E402
from postgrasp.vision.markers import DEFAULT_LAYOUT, Marker, MarkerLayout  # noqa: E402
from postgrasp.vision.tracker import CONFIRM_FRAMES, JumpConfirmation, MarkerTracker  # noqa: E402

BOARD = "charuco:7x5:0.03:0.022"


def cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "postgrasp", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


def _render(out, *args):
    from extras import require_gl

    require_gl()  # one skip line naming the apt package when no GL back-end loads
    r = cli("render", *args, "--out", out)
    if r.returncode != 0 and ("EGL or OSMesa" in r.stderr or "offscreen rendering failed" in r.stderr):
        pytest.skip("needs an offscreen GL back-end: apt-get install libegl1 (or libosmesa6)")
    if r.returncode != 0 and "mujoco" in r.stderr and "extra" in r.stderr:
        pytest.skip("needs mujoco (pip install 'postgrasp[mujoco]')")
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    """30 frames of the twin at random reachable states, with truth.jsonl and intrinsics.toml."""
    return _render(tmp_path_factory.mktemp("vision") / "frames", "--markers", "--poses", 30, "--seed", 3)


@pytest.fixture(scope="module")
def board_views(tmp_path_factory):
    return _render(tmp_path_factory.mktemp("vision") / "board", "--board", BOARD, "--poses", 10)


def read_jsonl(path):
    return [json.loads(line) for line in path.read_text().splitlines()]


# ----------------------------------------------------------------------------- pure parts


def test_layout_round_trip_and_bad_layouts_name_the_field(tmp_path):
    p = tmp_path / "layout.toml"
    p.write_text(DEFAULT_LAYOUT.dumps())
    assert MarkerLayout.load(p) == DEFAULT_LAYOUT
    m = DEFAULT_LAYOUT.markers
    with pytest.raises(ConfigError, match=r"markers\.marker\[1\]\.id = 0: is configured twice"):
        MarkerLayout("DICT_4X4_50", 0.03, (m[0], Marker(0, "palm", (0, 0, 0), (1, 0, 0), (0, 1, 0))))
    with pytest.raises(ConfigError, match=r"markers\.marker\[0\]\.id = 77: is not an id of DICT_4X4_50"):
        MarkerLayout("DICT_4X4_50", 0.03, (Marker(77, "object", (0, 0, 0), (1, 0, 0), (0, 1, 0)),) + m[2:])
    with pytest.raises(ConfigError, match="needs at least one marker on the palm"):
        MarkerLayout("DICT_4X4_50", 0.03, m[:2])
    with pytest.raises(ConfigError, match=r"markers\.marker\[0\]\.up.*orthogonal"):
        MarkerLayout("DICT_4X4_50", 0.03, (Marker(0, "object", (0, 0, 0), (1, 0, 0), (1, 0, 0)),) + m[2:])
    p.write_text(DEFAULT_LAYOUT.dumps().replace('dictionary = "DICT_4X4_50"', 'dictionary = "DICT_9X9_1"'))
    with pytest.raises(ConfigError, match=r"markers\.dictionary = 'DICT_9X9_1'"):
        MarkerLayout.load(p)


def test_board_specs_parse_or_fail_with_one_line():
    b = BoardSpec.parse("charuco:7x5:0.03:0.022")
    assert (b.cols, b.rows, b.square, b.marker, b.dictionary) == (7, 5, 0.03, 0.022, "DICT_5X5_100")
    assert BoardSpec.parse(str(b)) == b
    for bad in ("charuco:7x5:0.03", "chess:7x5:0.03:0.02", "charuco:7by5:0.03:0.02", "charuco:7x5:0.02:0.03",
                "charuco:7x5:0.03:0.02:DICT_NOPE", "charuco:30x30:0.03:0.02:DICT_4X4_50"):
        with pytest.raises(ConfigError, match=r"^--board = "):
            BoardSpec.parse(bad)


def test_intrinsics_round_trip_and_wrong_shapes(tmp_path):
    i = Intrinsics(640, 480, [[600.0, 0, 320], [0, 601.0, 240], [0, 0, 1]], [0.1, -0.2, 0, 0, 0], {"views": 3})
    p = tmp_path / "cam.toml"
    p.write_text(i.dumps())
    assert Intrinsics.load(p) == i
    with pytest.raises(ConfigError, match=r"camera\.matrix.*3x3"):
        Intrinsics(640, 480, [[600.0, 0, 320], [0, 601.0, 240]], [0.0] * 5)
    with pytest.raises(ConfigError, match=r"camera\.distortion.*4, 5, 8, 12, 14"):
        Intrinsics(640, 480, i.matrix, [0.1, 0.2, 0.3])
    p.write_text(i.dumps().replace("width = 640", "widht = 640"))
    with pytest.raises(ConfigError, match="camera needs exactly width, height, matrix, distortion"):
        Intrinsics.load(p)


def test_missing_extra_is_one_line(monkeypatch):
    from postgrasp.vision.markers import need_cv2

    monkeypatch.setitem(sys.modules, "cv2", None)
    with pytest.raises(ConfigError, match=r"needs the vision extra: pip install 'postgrasp\[vision\]'"):
        need_cv2("track")


def test_tag_geoms_leave_the_physics_unchanged():
    mujoco = pytest.importorskip("mujoco", reason="needs mujoco (pip install 'postgrasp[mujoco]')")
    from postgrasp.plants.mujoco import HandParams, build_mjcf
    from postgrasp.plants.mujoco.markers import TrackingCamera, marker_mjcf

    xml = build_mjcf(HandParams())
    xml2, assets = marker_mjcf(xml, DEFAULT_LAYOUT, TrackingCamera())
    m1 = mujoco.MjModel.from_xml_string(xml)
    m2 = mujoco.MjModel.from_xml_string(xml2, assets)
    assert m2.ngeom == m1.ngeom + len(DEFAULT_LAYOUT.markers) and m2.nbody == m1.nbody + 1
    for g in range(m1.ngeom):  # every original geom keeps its index
        assert mujoco.mj_id2name(m1, mujoco.mjtObj.mjOBJ_GEOM, g) == mujoco.mj_id2name(m2, mujoco.mjtObj.mjOBJ_GEOM, g)
    tags = range(m1.ngeom, m2.ngeom)
    assert all(m2.geom_contype[g] == 0 and m2.geom_conaffinity[g] == 0 for g in tags)
    np.testing.assert_array_equal(m1.body_mass, m2.body_mass[: m1.nbody])
    np.testing.assert_array_equal(m1.body_inertia, m2.body_inertia[: m1.nbody])
    d1, d2 = mujoco.MjData(m1), mujoco.MjData(m2)
    d1.ctrl[:] = d2.ctrl[:] = 0.004
    mujoco.mj_step(m1, d1, 600)
    mujoco.mj_step(m2, d2, 600)
    assert d1.ncon > 0
    np.testing.assert_array_equal(d1.qpos, d2.qpos)


def _judge_all(gate, poses):
    return [gate.judge(p) for p in poses]


def test_a_jump_is_confirmed_by_k_consistent_poses_then_accepted():
    gate = JumpConfirmation(max_jump_deg=5.0, confirm_frames=3)
    at_a, at_b = [[0.0, 0.0], [0.5, 0.2]], [[20.0, -8.0], [20.4, -8.1], [20.9, -8.3], [21.0, -8.0]]
    assert _judge_all(gate, at_a + at_b) == ["accept", "accept", "jump", "jump", "reacquired", "accept"]
    assert gate.reacquired == 1 and gate.last.tolist() == [21.0, -8.0]
    assert "pose [20.4, -8.1] is 19.9° from the last accepted [0.5, 0.2] (limit 5°; 2 of 3 consistent" in gate.detail
    # a glitch: one wild pose, then back near the last accepted one; the run starts over afterwards
    assert _judge_all(gate, [[40.0, 0.0], [21.2, -8.0], [40.0, 0.0], [40.0, 0.0]]) == ["jump", "accept", "jump", "jump"]
    assert "2 of 3 consistent frames" in gate.detail and gate.reacquired == 1
    # unrelated poses (each a jump from the one before) never confirm each other
    gate = JumpConfirmation(5.0, 3)
    unrelated = [[0, 0], [30, 0], [-30, 0], [0, 30], [0, -30], [30, 30], [-30, -30]]
    assert _judge_all(gate, unrelated) == ["accept"] + ["jump"] * 6 and gate.reacquired == 0
    assert gate.last.tolist() == [0, 0]


def test_confirm_frames_zero_never_one_at_once_and_bad_values():
    never, once = JumpConfirmation(5.0, 0), JumpConfirmation(5.0, 1)
    poses = [[0, 0]] + [[20, 0]] * 5
    assert _judge_all(never, poses) == ["accept"] + ["jump"] * 5 and "re-acquisition off" in never.detail
    assert _judge_all(once, poses) == ["accept", "reacquired"] + ["accept"] * 4 and once.reacquired == 1
    assert JumpConfirmation(5.0).confirm_frames == CONFIRM_FRAMES == 3
    from postgrasp.commands.vision import CONFIRM_FRAMES as CLI_DEFAULT
    from postgrasp.hardware.config import PoseSourceSpec

    assert CLI_DEFAULT == CONFIRM_FRAMES == PoseSourceSpec("camera").confirm_frames
    for bad in (-1, 1001, 2.5, True, "3"):
        with pytest.raises(ConfigError, match=r"^confirm_frames = .*must be an integer in 0\.\.1000"):
            JumpConfirmation(5.0, bad)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 4), st.lists(st.tuples(st.sampled_from([0.0, 3.0, 8.0, 30.0]), st.floats(-2, 2)), max_size=40))
def test_jump_confirmation_invariants(k, steps):
    """Accepted poses move at most the bound, except a re-acquisition, which ends K jumped poses that agree."""
    gate, pose, poses, verdicts = JumpConfirmation(5.0, k), np.zeros(2), [], []
    for big, small in steps:
        pose = pose + np.array([big, small])
        poses.append(pose.copy())
        verdicts.append(gate.judge(pose))
    last = None
    for i, (p, v) in enumerate(zip(poses, verdicts)):
        if v == "accept":
            assert last is None or np.max(np.abs(p - last)) <= 5.0
        elif v == "reacquired":
            assert k >= 1 and all(u in ("jump", "reacquired") for u in verdicts[i - k + 1:i + 1])
            run = poses[i - k + 1:i + 1]
            assert all(np.max(np.abs(b - a)) <= 5.0 for a, b in itertools.pairwise(run))
            assert all(np.max(np.abs(q - last)) > 5.0 for q in run)
        if v != "jump":
            last = p
    assert gate.reacquired == verdicts.count("reacquired") and (k > 0 or gate.reacquired == 0)


def test_hand_config_confirm_frames_key():
    from servo_emulator import example_hand_dict

    from postgrasp.hardware.config import hand_config_from_dict

    data = example_hand_dict("/dev/null", 9870)
    assert hand_config_from_dict(data).pose_source.confirm_frames == 3
    data["pose_source"]["confirm_frames"] = 5
    assert hand_config_from_dict(data).pose_source.confirm_frames == 5
    for bad in (-1, 1001, 2.5):
        data["pose_source"]["confirm_frames"] = bad
        with pytest.raises(ConfigError, match=r"pose_source\.confirm_frames"):
            hand_config_from_dict(data)


def test_track_exits_1_when_no_frame_gives_a_pose(tmp_path):
    src = tmp_path / "blank"
    src.mkdir()
    for k in range(3):
        cv2.imwrite(str(src / f"{k:04d}.png"), np.full((480, 640, 3), 128 + k, np.uint8))
    intr = tmp_path / "cam.toml"
    intr.write_text(Intrinsics(640, 480, [[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]], [0.0] * 5).dumps())
    out = tmp_path / "p.jsonl"
    r = cli("track", "--camera", src, "--intrinsics", intr, "--out", out, "--quiet")
    assert r.returncode == 1, r.stderr
    assert "no frame gave a pose (0 frames accepted, rejected: marker_missing 3)" in r.stderr
    assert [d["reason"] for d in read_jsonl(out)] == ["marker_missing"] * 3  # the run's record is written
    r = cli("track", "--camera", src, "--intrinsics", intr, "--out", tmp_path / "q.jsonl", "--sequence")
    assert r.returncode == 2 and "the first frame gives no pose" in r.stderr and not (tmp_path / "q.jsonl").exists()


# ----------------------------------------------------------------------------- rendered frames


def _two_states(frames, apart=1.5):
    """Two frame names whose true poses differ by more than ``apart`` degrees on an axis."""
    truth = read_jsonl(frames / "truth.jsonl")
    a = truth[0]
    b = next(t for t in truth if np.max(np.abs(np.subtract(t["pose"], a["pose"]))) > apart)
    return a["frame"], b["frame"], b["pose"]


def test_track_reacquires_after_a_jump_in_a_sequence(frames, tmp_path):
    import shutil

    a, b, b_true = _two_states(frames)
    src = tmp_path / "slip"
    src.mkdir()
    for k in range(8):  # the grasp held for 4 frames, then a slip to another pose held for 4
        shutil.copy(frames / (a if k < 4 else b), src / f"{k:04d}.png")
    args = ("--camera", src, "--intrinsics", frames / "intrinsics.toml", "--sequence", "--max-jump", 1.0)
    out = tmp_path / "p.jsonl"
    r = cli("track", *args, "--out", out)
    assert r.returncode == 0, r.stderr
    got = read_jsonl(out)
    assert [d.get("reason") for d in got] == [None] * 4 + ["jump", "jump", None, None]
    assert [d.get("event") for d in got] == [None] * 6 + ["reacquired", None]
    assert np.max(np.abs(np.subtract(got[6]["pose"], b_true))) < 0.3
    assert "1 of 3 consistent frames to re-acquire" in r.stderr and "0006.png re-acquired" in r.stderr
    assert "6 frames accepted, rejected: jump 2; re-acquired after a jump 1" in r.stdout
    # K = 0 (the tracker before re-acquisition): every later frame is a jump, still exit 0 (frames gave poses)
    r = cli("track", *args, "--confirm-frames", 0, "--out", out, "--quiet")
    assert r.returncode == 0 and "4 frames accepted, rejected: jump 4" in r.stdout
    # the same folder as independent stills (the default for a folder): every frame tracked on its own
    r = cli("track", *args[:-3], "--max-jump", 1.0, "--out", out, "--quiet")
    assert r.returncode == 0 and "8 frames (independent stills)" in r.stdout and "rejected: none" in r.stdout
    assert np.max(np.abs(np.subtract(read_jsonl(out)[-1]["pose"], b_true))) < 0.3


def test_a_folder_of_unrelated_stills_is_tracked_frame_by_frame(frames, tmp_path):
    import shutil

    truth = read_jsonl(frames / "truth.jsonl")
    order = [truth[0]] + sorted(truth[1:], key=lambda t: -t["pose"][1])  # zero first, then out of order
    src = tmp_path / "stills"
    src.mkdir()
    for k, t in enumerate(order):
        shutil.copy(frames / t["frame"], src / f"{k:04d}.png")
    out = tmp_path / "p.jsonl"
    r = cli("track", "--camera", src, "--intrinsics", frames / "intrinsics.toml", "--out", out, "--max-jump", 0.5)
    assert r.returncode == 0, r.stderr
    got = read_jsonl(out)
    assert "30 frames accepted, rejected: none" in r.stdout
    err = np.abs([np.subtract(d["pose"], t["pose"]) for d, t in zip(got, order)])
    assert np.all(np.percentile(err, 95, axis=0) <= 0.3), err


def test_camera_pose_source_reacquires_with_the_tracker(frames):
    from postgrasp.hardware.camera_source import CameraPoseSource
    from postgrasp.hardware.pose import PoseValidator
    from postgrasp.vision.frames import Frame

    a, b, b_true = _two_states(frames)
    imgs = {n: cv2.imread(str(frames / n)) for n in (a, b)}

    def stream():
        for k in range(8):
            yield Frame(f"frame-{k}", imgs[a if k < 4 else b], time.time())

    tr = MarkerTracker(Intrinsics.load(frames / "intrinsics.toml"), max_jump_deg=1.0)
    src = CameraPoseSource(stream(), tr, PoseValidator(2, max_age_s=5.0, max_jump_deg=1.0))
    src.open()
    deadline = time.monotonic() + 20.0
    while src.processed < 8 and time.monotonic() < deadline:
        time.sleep(0.05)
    src.close()
    assert src.reacquired == 1 and tr.reacquired == 1
    assert [e.reason for e in src.rejections()] == ["jump", "jump"]  # the tracker's; the validator follows it
    assert src.validator.accepted == 6 and np.max(np.abs(src.latest().pose - b_true)) < 0.3



def test_tracker_accuracy_on_rendered_frames(frames, tmp_path):
    out = tmp_path / "poses.jsonl"
    r = cli("track", "--camera", frames, "--intrinsics", frames / "intrinsics.toml", "--out", out,
            "--preview", tmp_path / "preview.png")
    assert r.returncode == 0, r.stderr
    assert "30 frames accepted, rejected: none" in r.stdout
    truth = {d["frame"]: d["pose"] for d in read_jsonl(frames / "truth.jsonl")}
    got = read_jsonl(out)
    assert [d["frame"] for d in got] == sorted(truth) and got[0]["pose"] == [0.0, 0.0]
    err = np.abs([np.subtract(d["pose"], truth[d["frame"]]) for d in got])
    span = np.abs(list(truth.values())).max(axis=0)
    assert span[0] > 2.0 and span[1] > 5.0  # the states move the object
    assert np.all(np.median(err, axis=0) <= 0.1), err
    assert np.all(np.percentile(err, 95, axis=0) <= 0.3), err
    assert cv2.imread(str(tmp_path / "preview.png")).shape == (480, 640, 3)


def test_track_sends_datagrams_stamped_at_capture_and_saves_the_zero(frames, tmp_path):
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(5.0)
    port = rx.getsockname()[1]
    zero = tmp_path / "zero.toml"
    t0 = time.time()
    r = cli("track", "--camera", frames, "--intrinsics", frames / "intrinsics.toml", "--send", f"127.0.0.1:{port}",
            "--zero", zero)
    assert r.returncode == 0, r.stderr
    msgs = [json.loads(rx.recv(65536)) for _ in range(30)]
    rx.close()
    assert all(set(m) == {"pose", "stamp"} and len(m["pose"]) == 2 for m in msgs)
    stamps = [m["stamp"] for m in msgs]
    assert t0 <= stamps[0] and stamps == sorted(stamps) and stamps[-1] <= time.time()
    assert msgs[0]["pose"] == [0.0, 0.0]
    # a saved zero: tracking a later frame still measures against frame 0's grasp
    q = MarkerTracker.load_zero(zero)
    tr = MarkerTracker(Intrinsics.load(frames / "intrinsics.toml"), zero=q)
    truth = read_jsonl(frames / "truth.jsonl")
    k = next(i for i in range(5, len(truth)) if np.max(np.abs(truth[i]["pose"])) > 1.0)  # away from the zero
    res = tr.estimate(cv2.imread(str(frames / truth[k]["frame"])))
    assert res.ok and np.max(np.abs(res.pose - truth[k]["pose"])) < 0.3


def test_track_signs_its_datagrams_with_key_file(frames, tmp_path):
    from postgrasp.hardware.pose import sign

    key = tmp_path / "pose.key"
    key.write_bytes(b"0123456789abcdef0123456789abcdef\n")
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(5.0)
    port = rx.getsockname()[1]
    r = cli("track", "--camera", frames, "--intrinsics", frames / "intrinsics.toml", "--send", f"127.0.0.1:{port}",
            "--key-file", key)
    assert r.returncode == 0, r.stderr
    data = rx.recv(65536)
    rx.close()
    payload, _, mac = data.rpartition(b"\n")
    assert sign(payload, key.read_bytes().strip()) == data and len(mac) == 64
    assert set(json.loads(payload)) == {"pose", "stamp"}
    for args, message in [(("--send", f"127.0.0.1:{port}", "--key-file", tmp_path / "nope.key"), "cannot be read"),
                          (("--out", tmp_path / "p.jsonl", "--key-file", key), "give --send HOST:PORT")]:
        r = cli("track", "--camera", frames, "--intrinsics", frames / "intrinsics.toml", *args)
        assert r.returncode == 2 and "--key-file" in r.stderr and message in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "p.jsonl").exists()

def test_camera_calibration_recovers_the_focal_length(board_views, tmp_path):
    out = tmp_path / "cam.toml"
    r = cli("camera", "calibrate", "--images", board_views, "--board", BOARD, "--out", out)
    assert r.returncode == 0, r.stderr
    got, true = Intrinsics.load(out), Intrinsics.load(board_views / "intrinsics.toml")
    assert abs(got.fx / true.fx - 1) < 0.01 and abs(got.fy / true.fy - 1) < 0.01
    assert got.dist[2] == got.dist[3] == got.dist[4] == 0.0  # tangential and k3 fixed
    assert got.info["reprojection_error_px"] < 0.5


def test_rejections_are_counted_while_running(frames, tmp_path):
    import shutil

    src = tmp_path / "mixed"
    src.mkdir()
    names = sorted(p.name for p in frames.glob("*.png"))[:6]
    for n in names:
        shutil.copy(frames / n, src / n)
    blank = np.full((480, 640, 3), 128, np.uint8)
    cv2.imwrite(str(src / "0002a.png"), blank)  # no tag in view
    (src / "0003a.png").write_bytes(b"not a png")  # unreadable
    out = tmp_path / "poses.jsonl"
    r = cli("track", "--camera", src, "--intrinsics", frames / "intrinsics.toml", "--out", out)
    assert r.returncode == 0, r.stderr
    got = {d["frame"]: d for d in read_jsonl(out)}
    assert got["0002a.png"] == {"frame": "0002a.png", "pose": None, "reason": "marker_missing"}
    assert got["0003a.png"]["reason"] == "unreadable"
    assert "6 frames accepted, rejected: unreadable 1, marker_missing 1" in r.stdout
    assert "0002a.png rejected (marker_missing): no object tag in view" in r.stderr
    # an implausible jump: a limit below the change between two frames
    tr = MarkerTracker(Intrinsics.load(frames / "intrinsics.toml"), max_jump_deg=0.01)
    imgs = [cv2.imread(str(frames / n)) for n in names[:2]]
    assert tr.estimate(imgs[0]).ok
    res = tr.estimate(imgs[1])
    assert res.reason == "jump" and tr.rejected["jump"] == 1


def test_camera_pose_source_feeds_the_runtime_validator(frames):
    from postgrasp.hardware.camera_source import CameraPoseSource
    from postgrasp.hardware.pose import PoseSource, PoseValidator
    from postgrasp.vision.frames import FrameSource

    tr = MarkerTracker(Intrinsics.load(frames / "intrinsics.toml"))
    src = CameraPoseSource(FrameSource(str(frames)), tr, PoseValidator(2, max_age_s=5.0, max_jump_deg=30.0))
    assert isinstance(src, PoseSource)
    src.open()
    reading = src.wait(time.monotonic(), time.monotonic() + 10.0)
    assert reading is not None and reading.pose.shape == (2,)
    deadline = time.monotonic() + 20.0
    while src.processed < 30 and time.monotonic() < deadline:
        time.sleep(0.05)
    src.close()
    truth = read_jsonl(frames / "truth.jsonl")
    assert np.max(np.abs(src.latest().pose - truth[-1]["pose"])) < 0.3
    assert src.rejections() == [] and src.validator.accepted == 30


def test_bad_input_is_one_line_exit_2_and_writes_nothing(frames, board_views, tmp_path):
    intr = frames / "intrinsics.toml"
    out = tmp_path / "p.jsonl"
    bad_intr = tmp_path / "bad.toml"
    bad_intr.write_text(intr.read_text().replace("distortion = [0.0, 0.0, 0.0, 0.0, 0.0]", "distortion = [0.0, 0.0]"))
    small = tmp_path / "small.toml"
    small.write_text(intr.read_text().replace("width = 640", "width = 320"))
    layout = tmp_path / "layout.toml"
    layout.write_text(DEFAULT_LAYOUT.dumps().replace("id = 11", "id = 60"))
    empty = tmp_path / "empty"
    empty.mkdir()
    cases = [
        (("--camera", board_views, "--intrinsics", intr, "--sequence"),
         "the first frame gives no pose: no object tag in view"),
        (("--camera", empty, "--intrinsics", intr), "folder holds no images"),
        (("--camera", tmp_path / "nope", "--intrinsics", intr), "is not a camera index, a video file or a folder"),
        (("--camera", "97", "--intrinsics", intr), "camera index cannot be opened"),
        (("--camera", frames, "--intrinsics", bad_intr), "camera.distortion = [0.0, 0.0]"),
        (("--camera", frames, "--intrinsics", small), "frames must be 320x480 as the intrinsics say"),
        (("--camera", frames, "--intrinsics", intr, "--layout", layout), "markers.marker[3].id = 60: is not an id"),
        (("--camera", frames, "--intrinsics", intr, "--send", "localhost"), "--send = 'localhost': must be HOST:PORT"),
        (("--camera", frames, "--intrinsics", intr, "--confirm-frames", "-1"), "--confirm-frames = -1: must be"),
    ]
    for args, message in cases:
        r = cli("track", *args, "--out", out)
        assert r.returncode == 2, (args, r.stderr)
        assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert not out.exists()
    r = cli("camera", "calibrate", "--images", board_views, "--board", "charuco:7x5:0.03", "--out", tmp_path / "c.toml")
    assert r.returncode == 2 and "--board = 'charuco:7x5:0.03': must be" in r.stderr
    r = cli("camera", "calibrate", "--images", frames, "--board", BOARD, "--out", tmp_path / "c.toml")
    assert r.returncode == 2 and "needs at least 3 images showing the board" in r.stderr
    r = cli("render", "--markers", "--poses", 2, "--out", frames)
    assert r.returncode == 2 and "must be a new or empty folder" in r.stderr
    assert not (tmp_path / "c.toml").exists()


def test_camera_board_writes_printable_pngs(tmp_path):
    out = tmp_path / "board.png"
    r = cli("camera", "board", "--out", out, "--dpi", 200)
    assert r.returncode == 0, r.stderr
    board = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    px = 200 / 0.0254
    sq = round(0.03 * px)
    assert board.shape == (6 * sq, 8 * sq)  # 7 x 5 squares and half a square of margin
    sheet = cv2.imread(str(tmp_path / "board-markers.png"), cv2.IMREAD_GRAYSCALE)
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    _, ids, _ = det.detectMarkers(sheet)
    assert sorted(ids.ravel().tolist()) == [m.id for m in DEFAULT_LAYOUT.markers]
