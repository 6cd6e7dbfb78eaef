"""The live view (postgrasp.io.live, ``--live`` on simulate and run): a real Foxglove WebSocket client."""

from __future__ import annotations

import json
import re
import socket
import struct
import subprocess
import sys
import time

import pytest

from extras import require

require("live")
websockets_sync = pytest.importorskip("websockets.sync.client")

from postgrasp.errors import InputError  # noqa: E402
from postgrasp.io.live import LIVE_TOPICS, LiveView, parse_address  # noqa: E402
from postgrasp.io.mcap import TOPICS  # noqa: E402

# foxglove-sdk >= 0.2x negotiates "foxglove.sdk.v1", the renamed "foxglove.websocket.v1" (same messages); a client
# offers both, as the Foxglove app does, and older servers pick the old name.
SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]


def _start(args):
    p = subprocess.Popen([sys.executable, "-m", "postgrasp", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    line = p.stderr.readline()
    m = re.search(r"ws://127\.0\.0\.1:(\d+)", line)
    assert m, line + p.stderr.read()
    return p, int(m.group(1))


def _collect(port: int, timeout: float = 30.0):
    """Connect, read the advertisement, subscribe to every channel, collect messages until the server closes."""
    channels, messages = {}, []
    with websockets_sync.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, open_timeout=10) as ws:
        assert ws.subprotocol in SUBPROTOCOLS
        end = time.monotonic() + timeout
        subscribed = False
        while time.monotonic() < end:
            try:
                raw = ws.recv(timeout=max(0.1, end - time.monotonic()))
            except Exception:  # the server stopped after the episode: connection closed
                break
            if isinstance(raw, str):
                msg = json.loads(raw)
                if msg.get("op") == "advertise":
                    for ch in msg["channels"]:
                        channels[ch["id"]] = ch
                    if not subscribed and all(t in {c["topic"] for c in channels.values()} for t in LIVE_TOPICS):
                        subs = [{"id": i, "channelId": cid} for i, cid in enumerate(channels)]
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                        by_sub = {i: channels[cid] for i, cid in enumerate(channels)}
                        subscribed = True
                continue
            assert raw[0] == 0x01  # message data: opcode, subscription id, timestamp, payload
            sub, stamp = struct.unpack_from("<IQ", raw, 1)
            messages.append((by_sub[sub]["topic"], stamp, raw[13:]))
    return channels, messages


def _watch(args):
    """Run ``postgrasp ARGS --live 127.0.0.1:0 --live-wait 30`` with a viewer: (channels, messages, stdout)."""
    p, port = _start([*args, "--live", "127.0.0.1:0", "--live-wait", "30"])
    try:
        channels, messages = _collect(port)
    finally:
        out, err = p.communicate(timeout=60)
    assert p.returncode == 0, err
    return channels, messages, out


def test_simulate_live_streams_the_log_channels_and_foxglove_types():
    channels, messages, out = _watch(["simulate", "--preset", "paper-2d", "--target", "15", "-8"])
    topics = {c["topic"]: c for c in channels.values()}
    assert set(TOPICS) | set(LIVE_TOPICS) <= set(topics)
    assert topics["/postgrasp/tf"]["schemaName"] == "foxglove.FrameTransform"
    assert topics["/postgrasp/scene"]["schemaName"] == "foxglove.SceneUpdate"
    assert topics["/postgrasp/log"]["schemaName"] == "foxglove.Log"
    assert topics["/postgrasp/observation"]["encoding"] == "json"
    obs = [json.loads(d) for t, _, d in messages if t == "/postgrasp/observation"]
    steps = int(re.search(r"(\d+) steps?,", out).group(1))
    assert [o["k"] for o in obs] == list(range(steps + 1))  # every step arrived, in order
    assert obs[-1]["error"] < 1.5
    plans = [json.loads(d) for t, _, d in messages if t == "/postgrasp/plan"]
    assert len(plans) == steps and all(len(p["actions"]) == 3 for p in plans)
    assert sum(t == "/postgrasp/tf" for t, _, _ in messages) == steps + 1
    assert sum(t == "/postgrasp/scene" for t, _, _ in messages) == 1  # once per subscription
    stop = [json.loads(d) for t, _, d in messages if t == "/postgrasp/stop"]
    assert stop and stop[0]["reason"] == "success"
    logs = [json.loads(d) for t, _, d in messages if t == "/postgrasp/log"]
    assert any(m["message"].startswith("stop: success") for m in logs)


def test_run_live_on_a_simulated_hand_streams_the_runtime_steps(tmp_path):
    require("mcap")
    from servo_emulator import example_hand_dict, toml_dumps

    data = example_hand_dict("/dev/null", 0)
    data["motors"] = {"backend": "plant"}
    data["pose_source"] = {"kind": "plant"}
    path = tmp_path / "sim-hand.toml"
    path.write_text(toml_dumps(data))
    channels, messages, _ = _watch(["run", "--config", str(path), "--target", "10", "5", "--quiet"])
    timing = [json.loads(d) for t, _, d in messages if t == "/postgrasp/timing"]
    obs = [json.loads(d) for t, _, d in messages if t == "/postgrasp/observation"]
    assert timing and all(m["step"] > 0 for m in timing)
    assert obs and obs[-1]["error"] < 1.5 and obs[0]["present"] is not None
    assert any(t == "/postgrasp/tf" for t, _, _ in messages)
    assert [json.loads(d)["reason"] for t, _, d in messages if t == "/postgrasp/stop"] == ["success"]


def test_quaternion_of_the_rotation_vector():
    from postgrasp.io.live import _quaternion

    x, y, z, w = _quaternion([90.0, 0.0, 0.0])
    assert (x, y, z) == pytest.approx((2 ** -0.5, 0.0, 0.0)) and w == pytest.approx(2 ** -0.5)
    assert _quaternion([0.0, 0.0, 0.0]) == (0.0, 0.0, 0.0, 1.0)


@pytest.mark.parametrize("value,any_host,ok", [
    ("8765", False, ("127.0.0.1", 8765)), ("localhost:9000", False, ("localhost", 9000)),
    ("[::1]:9001", False, ("::1", 9001)), ("0.0.0.0:8765", True, ("0.0.0.0", 8765)),
    ("0.0.0.0:8765", False, None), ("192.168.1.4:8765", False, None), ("x:y", False, None), ("70000", False, None),
])
def test_parse_address(value, any_host, ok):
    if ok is None:
        with pytest.raises(InputError):
            parse_address(value, any_host)
    else:
        assert parse_address(value, any_host) == ok


def _free_port_taken():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    return s, s.getsockname()[1]


@pytest.mark.parametrize("extra", [["--live", "0.0.0.0:8765"], ["--live", "10.1.2.3:8765"], "taken",
                                   ["--live-any-host"], ["--live", "8765", "--live-wait", "-1"]])
def test_bad_live_arguments_exit_2_one_line_nothing_started(tmp_path, extra):
    holder = None
    if extra == "taken":
        holder, port = _free_port_taken()
        extra = ["--live", f"127.0.0.1:{port}"]
    log = tmp_path / "run.mcap"
    try:
        p = subprocess.run([sys.executable, "-m", "postgrasp", "simulate", "--preset", "paper-2d", "--target", "15",
                            "-8", "--log", str(log), *extra], capture_output=True, text=True, timeout=60)
    finally:
        if holder is not None:
            holder.close()
    assert p.returncode == 2 and p.stdout == ""
    assert len(p.stderr.strip().splitlines()) == 1 and "--live" in p.stderr
    assert not log.exists()


def test_port_in_use_is_an_input_error_in_the_library():
    holder, port = _free_port_taken()
    try:
        with pytest.raises(InputError, match="port is in use"):
            LiveView("127.0.0.1", port)
    finally:
        holder.close()
    with LiveView("127.0.0.1", 0) as view:
        assert view.port > 0 and set(view.topics) == set(TOPICS) | set(LIVE_TOPICS)
