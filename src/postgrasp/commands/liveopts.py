"""``--live [HOST:]PORT``, ``--live-any-host`` and ``--live-wait`` for the commands that run the loop
(``simulate``, ``run``); the server is :class:`postgrasp.io.live.LiveView`."""

from __future__ import annotations

import sys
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
    parser.add_argument("--live-wait", type=float, default=0.0, metavar="S",
                        help="with --live: wait up to S seconds for a viewer to subscribe before starting (default 0)")


def start_live(args, axes, name: str):
    """The :class:`~postgrasp.io.live.LiveView` the arguments ask for (None without ``--live``).

    Checks everything first: a bad address, a non-loopback host without
    ``--live-any-host`` or a port in use is a ConfigError naming ``--live``
    and nothing is started.
    """
    if getattr(args, "live", None) is None:
        if getattr(args, "live_any_host", False):
            raise ConfigError("--live-any-host", True, "is for --live")
        return None
    if not args.live_wait >= 0:
        raise ConfigError("--live-wait", args.live_wait, "must be >= 0")
    from ..io.live import LiveView, parse_address

    try:
        host, port = parse_address(args.live, any_host=args.live_any_host)
        view = LiveView(host, port, axes=axes, name=name)
    except InputError as exc:
        raise ConfigError("--live", exc.value, exc.reason) from None
    print(f"# live view: ws://{host}:{view.port} (Foxglove: open connection, Foxglove WebSocket)", file=sys.stderr,
          flush=True)
    if args.live_wait > 0:
        if view.wait_for_client(args.live_wait):
            time.sleep(SETTLE)  # a viewer subscribes to its channels one after the other
        else:
            print(f"# live view: no viewer after {args.live_wait:g} s; starting anyway", file=sys.stderr, flush=True)
    return view


def stop_live(view) -> None:
    """Let queued messages reach connected viewers, then stop the server."""
    if view is None:
        return
    if view._subscribed.is_set():
        time.sleep(DRAIN)
    view.close()
