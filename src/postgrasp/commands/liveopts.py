"""``--live [HOST:]PORT``, ``--live-any-host``, ``--live-origin URL`` and ``--live-wait`` for the commands
that run the loop (``simulate``, ``run``); the server is :class:`postgrasp.io.live.LiveView`.

Refused connections (a browser origin not allowed, no supported subprotocol offered, a handshake not
sent in time) are printed on
stderr as they happen (the first of each origin and reason; then counted) and summed up when the
server stops."""

from __future__ import annotations

import sys
import threading
import time

from ..errors import ConfigError, InputError

#: Seconds the server stays up after the episode while a viewer is connected (queued messages reach it).
DRAIN = 0.5
#: Seconds to wait after a viewer's first subscription (--live-wait) for its other subscriptions.
SETTLE = 0.2


def add_live_args(parser) -> None:
    """Add the live-view options to ``parser``."""
    parser.add_argument("--live", metavar="[HOST:]PORT",
                        help="stream the run to Foxglove over WebSocket (pip extra live; loopback unless --live-any-host)")
    parser.add_argument("--live-any-host", action="store_true",
                        help="allow --live on a non-loopback address (the stream carries the robot's state)")
    parser.add_argument("--live-origin", action="append", default=[], metavar="URL",
                        help="with --live: also allow browser pages of this origin, e.g. https://app.foxglove.dev "
                        "(repeatable; loopback origins and clients that send no Origin are always allowed)")
    parser.add_argument("--live-wait", type=float, default=0.0, metavar="S",
                        help="with --live: wait up to S seconds for a viewer to subscribe before starting (default 0)")


def start_live(args, axes, name: str):
    """The :class:`~postgrasp.io.live.LiveView` the arguments ask for (None without ``--live``).

    Checks everything first: a bad address, a non-loopback host without
    ``--live-any-host`` or a port in use is a ConfigError naming ``--live``
    and nothing is started.
    """
    origins = getattr(args, "live_origin", None) or []
    if getattr(args, "live", None) is None:
        if getattr(args, "live_any_host", False):
            raise ConfigError("--live-any-host", True, "is for --live")
        if origins:
            raise ConfigError("--live-origin", origins[0], "is for --live")
        return None
    if not args.live_wait >= 0:
        raise ConfigError("--live-wait", args.live_wait, "must be >= 0")
    from ..io.live import LiveView, parse_address, parse_origin

    try:
        allowed = [parse_origin(o) for o in origins]
    except InputError as exc:
        raise ConfigError("--live-origin", exc.value, exc.reason) from None
    try:
        host, port = parse_address(args.live, any_host=args.live_any_host)
        view = LiveView(host, port, axes=axes, name=name, origins=allowed, on_refused=_RefusalLog())
    except InputError as exc:
        raise ConfigError("--live", exc.value, exc.reason) from None
    print(f"# live view: {view.url} (Foxglove: open connection, Foxglove WebSocket)", file=sys.stderr, flush=True)
    if args.live_wait > 0:
        if view.wait_for_client(args.live_wait):
            time.sleep(SETTLE)  # a viewer subscribes to its channels one after the other
        else:
            print(f"# live view: no viewer after {args.live_wait:g} s; starting anyway", file=sys.stderr, flush=True)
    return view


class _RefusalLog:
    """``on_refused`` of the live view: one stderr line for the first refusal of each (reason, origin)."""

    def __init__(self):
        self.seen: set = set()
        self.lock = threading.Lock()

    def __call__(self, reason: str, value, peer) -> None:
        from ..io.live import SUBPROTOCOLS, host_port

        with self.lock:
            if (reason, value) in self.seen or len(self.seen) >= 10:  # bounded: the values are the client's choice
                return
            self.seen.add((reason, value))
        who = host_port(peer)
        if reason == "origin":
            why = f"Origin {value} is not allowed (HTTP 403; allow it with --live-origin {value})"
        elif reason == "subprotocol":
            why = (f"it offered the WebSocket subprotocol(s) {value or 'none'} (HTTP 400; a Foxglove client offers "
                   f"{SUBPROTOCOLS[0]} or {SUBPROTOCOLS[1]})")
        elif reason == "handshake_timeout":
            why = "no WebSocket handshake in time (closed)"
        else:
            why = "handshake request too large (HTTP 431)"
        print(f"# live view: refused a connection from {who}: {why}; further ones are counted", file=sys.stderr,
              flush=True)


def stop_live(view) -> None:
    """Let queued messages reach connected viewers, then stop the server (every client socket closed)."""
    if view is None:
        return
    if view._subscribed.is_set():
        time.sleep(DRAIN)
    view.close()
    if view.refused:
        counts = ", ".join(f"{k} {v}" for k, v in sorted(view.refused.items()))
        print(f"# live view: refused connections: {counts}", file=sys.stderr, flush=True)
