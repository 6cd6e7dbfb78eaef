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
from postgrasp.io.live import (  # noqa: E402
    HANDSHAKE_TIMEOUT, LIVE_TOPICS, RELAY_BUFFER, LiveView, host_port, origin_allowed, parse_address, parse_origin,
    ws_url)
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


def _collect(port: int, timeout: float = 30.0, url: str | None = None, subprotocols=SUBPROTOCOLS):
    """Connect, read the advertisement, subscribe to every channel, collect messages until the server closes."""
    channels, messages = {}, []
    with websockets_sync.connect(url or f"ws://127.0.0.1:{port}", subprotocols=subprotocols, open_timeout=10) as ws:
        assert ws.subprotocol in subprotocols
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


def test_simulate_live_streams_the_log_channels_and_foxglove_types(tmp_path):
    log = tmp_path / "run.mcap"
    channels, messages, out = _watch(["simulate", "--preset", "paper-2d", "--target", "15", "-8", "--log", str(log)])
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
    # one definition of the scene: the viewer got exactly the file's transforms and scene, bytes and times
    from mcap.reader import make_reader

    with open(log, "rb") as fh:
        filed = [(c.topic, m.log_time, m.data) for _, c, m in make_reader(fh).iter_messages(topics=list(LIVE_TOPICS))]
    assert [m for m in messages if m[0] in LIVE_TOPICS] == filed
    assert all(topics[t]["encoding"] == "json" and json.loads(topics[t]["schema"]) == TOPICS[t] for t in LIVE_TOPICS)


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


def test_a_viewer_that_subscribes_late_gets_the_scene_once():
    require("mcap")
    from postgrasp import paper_config
    from postgrasp.io.mcap import EpisodeLogger

    cfg = paper_config("2d")
    with LiveView("127.0.0.1", 0) as view:
        log = EpisodeLogger(None, cfg, [15.0, -8.0], live=view)  # the scene is written now, nobody watching
        with websockets_sync.connect(view.url, subprotocols=SUBPROTOCOLS, open_timeout=5) as ws:
            by_id = _subscribe_all(ws)
            assert view.wait_for_client(5)
            time.sleep(0.2)  # the SDK adds the subscriptions one after the other (liveopts.SETTLE)
            got = []
            for k in range(3):
                log.observation(k, [1.0 * k, 0.0], [45.0] * 5)
            end = time.monotonic() + 5
            while time.monotonic() < end and len(got) < 7:
                raw = ws.recv(timeout=5)
                if isinstance(raw, bytes):
                    got.append((by_id[struct.unpack_from("<I", raw, 1)[0]], json.loads(raw[13:])))
        log.close()
    scenes = [d for t, d in got if t == "/postgrasp/scene"]
    assert len(scenes) == 1 and [e["id"] for e in scenes[0]["entities"]] == ["palm", "object"]
    assert [d["rotation"]["w"] < 1.0 for t, d in got if t == "/postgrasp/tf"] == [False, True, True]
    assert len(got) == 7  # 3 observations, their 3 transforms, the scene


def test_quaternion_of_the_rotation_vector():
    from postgrasp.io.scene import quaternion as _quaternion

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
                                   ["--live-any-host"], ["--live", "8765", "--live-wait", "-1"],
                                   ["--live", "8765", "--live-origin", "app.foxglove.dev"],
                                   ["--live-origin", "https://app.foxglove.dev"]])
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


# ----------------------------------------------------------------------------- Origin, idle and stalled clients


@pytest.mark.parametrize("origin,ok", [
    (None, True), ("http://localhost", True), ("http://localhost:5173", True), ("https://LOCALHOST:8443/", True),
    ("http://127.0.0.1:8080", True), ("http://127.1.2.3", True), ("http://[::1]:3000", True),
    ("https://app.foxglove.dev", True),  # allowed below
    ("https://app.foxglove.dev:444", False), ("http://evil.example", False), ("http://localhost.evil.example", False),
    ("http://127.0.0.1.evil.example", False), ("null", False), ("file://", False), ("ftp://localhost", False),
    ("http://user@localhost", False), ("", False),
])
def test_origin_allowed(origin, ok):
    assert origin_allowed(origin, (parse_origin("https://app.foxglove.dev/"),)) is ok


def test_parse_origin_normalises_or_names_the_flag():
    assert parse_origin("HTTPS://App.Foxglove.dev/") == "https://app.foxglove.dev"
    assert parse_origin("http://[::1]:8080") == "http://[::1]:8080"
    for bad in ("app.foxglove.dev", "ws://x.example", "https://x.example/path", "https://", "http://x:99999"):
        with pytest.raises(InputError, match=r"^--live-origin = .*must be an origin"):
            parse_origin(bad)


def _raw_handshake(port: int, origin: str | None) -> bytes:
    """Send a WebSocket upgrade request over a raw socket; the server's answer (its first bytes)."""
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        head = (f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                f"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
                f"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n" + (f"Origin: {origin}\r\n" if origin else "") + "\r\n")
        s.sendall(head.encode())
        return s.recv(200)


def test_a_foreign_origin_gets_403_and_is_counted_loopback_and_none_connect():
    from websockets.exceptions import InvalidStatus

    refusals = []
    with LiveView("127.0.0.1", 0, origins=["https://app.foxglove.dev"],
                  on_refused=lambda *a: refusals.append(a)) as view:
        with pytest.raises(InvalidStatus) as exc:
            websockets_sync.connect(f"ws://127.0.0.1:{view.port}", subprotocols=SUBPROTOCOLS,
                                    origin="http://evil.example", open_timeout=5)
        assert exc.value.response.status_code == 403
        assert _raw_handshake(view.port, "http://localhost.evil.example").startswith(b"HTTP/1.1 403 Forbidden")
        assert view.refused == {"origin": 2}
        assert [(r, o) for r, o, _ in refusals] == [("origin", "http://evil.example"),
                                                    ("origin", "http://localhost.evil.example")]
        for origin in (None, "http://localhost:5173", "http://127.0.0.1", "https://app.foxglove.dev"):
            with websockets_sync.connect(f"ws://127.0.0.1:{view.port}", subprotocols=SUBPROTOCOLS, origin=origin,
                                         open_timeout=5) as ws:
                assert ws.subprotocol in SUBPROTOCOLS
                assert json.loads(ws.recv(timeout=5))["op"] == "serverInfo"
        assert _raw_handshake(view.port, None).startswith(b"HTTP/1.1 101")
        assert view.refused == {"origin": 2} and view.gate.relayed == 5


def _subscribe_all(ws) -> dict[int, str]:
    """Subscribe to every channel once all are advertised: subscription id -> topic."""
    channels: dict = {}
    end = time.monotonic() + 10
    while time.monotonic() < end and not set(TOPICS) <= {c["topic"] for c in channels.values()}:
        msg = ws.recv(timeout=5)
        if isinstance(msg, str) and json.loads(msg).get("op") == "advertise":
            channels.update({c["id"]: c for c in json.loads(msg)["channels"]})
    ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": i, "channelId": c}
                                                             for i, c in enumerate(channels)]}))
    return {i: channels[c]["topic"] for i, c in enumerate(channels)}


def test_idle_and_stalled_clients_never_block_publish_or_close():
    view = LiveView("127.0.0.1", 0)
    idle = socket.create_connection(("127.0.0.1", view.port))  # connects, never sends a byte
    with websockets_sync.connect(f"ws://127.0.0.1:{view.port}", subprotocols=SUBPROTOCOLS, open_timeout=5,
                                 max_queue=1, ping_interval=None, close_timeout=1) as stalled:
        _subscribe_all(stalled)
        assert view.wait_for_client(5)
        stalled.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # and never read again
        payload = json.dumps({"k": 0, "pad": "x" * 60000}).encode()
        worst = 0.0
        for k in range(400):  # 24 MB: far beyond the relay's buffer and the sockets' (the SDK drops the oldest)
            t0 = time.perf_counter()
            view.publish("/postgrasp/observation", payload, k)
            worst = max(worst, time.perf_counter() - t0)
            time.sleep(0.001)
        assert worst < 0.05
        end = time.monotonic() + 5
        while view._queue and time.monotonic() < end:  # the hand-over to the SDK did not stall either
            time.sleep(0.01)
        assert not view._queue
        end = time.monotonic() + 3  # the client really stalled: the relay's buffer for it fills up (and stays full)
        while max(len(c.to_client) for c in view.gate._conns) < RELAY_BUFFER and time.monotonic() < end:
            time.sleep(0.01)
        assert max(len(c.to_client) for c in view.gate._conns) >= RELAY_BUFFER
        t0 = time.monotonic()
        view.close()
        assert time.monotonic() - t0 < 2.0
        idle.settimeout(2)
        assert idle.recv(1) == b""  # every client socket closed by the server
        idle.close()


def test_a_connection_that_sends_no_handshake_is_closed_after_the_timeout():
    with LiveView("127.0.0.1", 0) as view:
        idle = socket.create_connection(("127.0.0.1", view.port))
        idle.settimeout(HANDSHAKE_TIMEOUT + 3)
        t0 = time.monotonic()
        assert idle.recv(1) == b""
        assert HANDSHAKE_TIMEOUT - 0.1 <= time.monotonic() - t0 <= HANDSHAKE_TIMEOUT + 1.0
        assert view.refused == {"handshake_timeout": 1}
        idle.close()


def test_run_exits_with_an_idle_connection_and_refuses_a_foreign_origin(tmp_path):
    require("mcap")
    from servo_emulator import example_hand_dict, toml_dumps
    from websockets.exceptions import InvalidStatus

    data = example_hand_dict("/dev/null", 0)
    data["motors"] = {"backend": "plant"}
    data["pose_source"] = {"kind": "plant"}
    path = tmp_path / "sim-hand.toml"
    path.write_text(toml_dumps(data))
    p, port = _start(["run", "--config", str(path), "--target", "10", "5", "--quiet", "--live", "127.0.0.1:0",
                      "--live-wait", "30"])
    try:
        idle = socket.create_connection(("127.0.0.1", port))  # held open for the whole run
        with pytest.raises(InvalidStatus, match="403"):
            websockets_sync.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, origin="http://evil.example",
                                    open_timeout=5)
        _, messages = _collect(port)
        t0 = time.monotonic()
        out, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 0, err
    assert time.monotonic() - t0 < 5.0
    assert [json.loads(d)["reason"] for t, _, d in messages if t == "/postgrasp/stop"] == ["success"]
    assert "refused a connection from 127.0.0.1:" in err and "Origin http://evil.example is not allowed" in err
    assert re.search(r"refused connections: .*origin 1", err), err
    idle.close()


# ----------------------------------------------------------------------------- subprotocols and IPv6


@pytest.mark.parametrize("offered,chosen", [
    (["foxglove.websocket.v1"], "foxglove.websocket.v1"),  # the old name alone: served, answered with it
    (["foxglove.sdk.v1"], "foxglove.sdk.v1"),
    (["foxglove.websocket.v1", "foxglove.sdk.v1"], "foxglove.sdk.v1"),
])
def test_a_client_offering_either_subprotocol_gets_the_stream(offered, chosen):
    with LiveView("127.0.0.1", 0) as view:
        with websockets_sync.connect(view.url, subprotocols=offered, open_timeout=5) as ws:
            assert ws.subprotocol == chosen
            assert json.loads(ws.recv(timeout=5))["op"] == "serverInfo"
            by_id = _subscribe_all(ws)
            assert view.wait_for_client(5)
            time.sleep(0.2)
            view.publish("/postgrasp/fault", b'{"k": 7, "kind": "test", "message": "m"}', 123)
            raw = ws.recv(timeout=5)
            while isinstance(raw, str):
                raw = ws.recv(timeout=5)
            sub, stamp = struct.unpack_from("<IQ", raw, 1)
            assert (by_id[sub], stamp, json.loads(raw[13:])["k"]) == ("/postgrasp/fault", 123, 7)
        assert view.gate.renamed == (chosen == "foxglove.websocket.v1") and not view.refused


@pytest.mark.parametrize("offered", [None, ["foxglove.websocket.v2"]])
def test_a_client_offering_no_known_subprotocol_gets_400_naming_them(offered, capsys):
    from websockets.exceptions import InvalidStatus

    from postgrasp.commands.liveopts import _RefusalLog

    with LiveView("127.0.0.1", 0, on_refused=_RefusalLog()) as view:
        with pytest.raises(InvalidStatus) as exc:
            websockets_sync.connect(view.url, subprotocols=offered, open_timeout=5)
        assert exc.value.response.status_code == 400
        body = bytes(exc.value.response.body).decode()
        assert body.count("\n") == 1 and "foxglove.sdk.v1" in body and "foxglove.websocket.v1" in body
        assert f"offered: {offered[0] if offered else 'none'}" in body
        assert view.refused == {"subprotocol": 1} and view.gate.relayed == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "refused a connection from 127.0.0.1:" in err[0] and "HTTP 400" in err[0]
    assert "foxglove.sdk.v1 or foxglove.websocket.v1" in err[0]


def test_urls_and_peers_bracket_ipv6():
    assert ws_url("127.0.0.1", 8765) == "ws://127.0.0.1:8765"
    assert ws_url("::1", 8765) == "ws://[::1]:8765" and ws_url("[::1]", 1) == "ws://[::1]:1"
    assert ws_url("localhost", 9) == "ws://localhost:9"
    assert host_port(("::1", 50312, 0, 0)) == "[::1]:50312" and host_port(("127.0.0.1", 5)) == "127.0.0.1:5"


def _ipv6_loopback() -> bool:
    try:
        with socket.socket(socket.AF_INET6) as s:
            s.bind(("::1", 0))
        return True
    except OSError:
        return False


@pytest.mark.skipif(not _ipv6_loopback(), reason="no IPv6 loopback (::1) on this machine")
def test_simulate_on_ipv6_prints_a_valid_url_that_connects():
    p = subprocess.Popen([sys.executable, "-m", "postgrasp", "simulate", "--preset", "paper-2d", "--target", "15",
                          "-8", "--live", "[::1]:0", "--live-wait", "30"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        line = p.stderr.readline()
        m = re.search(r"(ws://\S+)", line)
        assert m and re.fullmatch(r"ws://\[::1\]:\d+", m.group(1)), line
        _, messages = _collect(0, url=m.group(1))
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 0, err
    assert [json.loads(d)["reason"] for t, _, d in messages if t == "/postgrasp/stop"] == ["success"]
