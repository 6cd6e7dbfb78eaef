"""A twin of a hand: emulated servos whose goal positions drive a plant, and the plant's pose on UDP.

What a real hand is to ``postgrasp run``, ``hand check`` and ``hand calibrate``, in software:

- a Protocol 2.0 servo chain on a pseudo-terminal (:class:`~postgrasp.hardware.emulator.ServoEmulator`),
  one servo per ``[[motors.servo]]`` of the hand config, starting at the planner's initial references;
- a plant (the paper's table plant, or the MuJoCo hand) driven by the servos' goal positions through
  the hand's transmission (:class:`~postgrasp.hardware.motors.ReferenceFollower`: a change of
  references by one action's increment executes that action);
- the plant's pose, streamed as the JSON datagrams of the UDP pose source to the hand config's
  ``pose_source`` host and port every ``period_s``, stamped when measured (signed with the
  hand config's ``key_file``, when it names one; sent from an ephemeral port of the host); or, with a
  :class:`CameraView`, the estimate of the marker tracker on frames rendered from the plant's state
  (the camera's pose, not the truth; a frame the tracker rejects sends nothing).

A slow plant (MuJoCo) runs in a worker thread (``threaded=True``): while it carries out a motion
the servos are frozen (they report "moving" and do not settle) and the stream keeps sending the
last pose, so the runtime's "first valid pose after the motion settled" is the plant's outcome.
A plant that refuses a motion (a lost grasp) stops the stream, as a tracker that lost the object:
the runtime's pose watchdog sees it.

Stream faults for tests: ``stall`` (stop sending), ``nan`` (send NaN poses), ``jump`` (degrees
added to every pose sent), ``delay_s`` (every datagram is stamped when its pose is measured and sent
that much later: a slow tracker or network).  :func:`serve` runs a twin until SIGINT or SIGTERM (``postgrasp twin``).
"""

from __future__ import annotations

import collections
import json
import signal
import sys
import threading
import time

import numpy as np

from .errors import ConfigError

__all__ = ["Twin", "CameraView", "plant_config", "serve"]


class CameraView:
    """The MuJoCo plant seen by the twin's tracking camera: rendered frames through a marker tracker.

    Create and use it in one thread (its GL context belongs to that thread).

    Parameters
    ----------
    plant : MujocoPlant
    axes : sequence of str
        The pose axes to report (the planner's).
    """

    def __init__(self, plant, axes):
        from .plants.mujoco.markers import MarkerScene
        from .vision.markers import DEFAULT_LAYOUT
        from .vision.tracker import MarkerTracker

        self.scene = MarkerScene(plant, DEFAULT_LAYOUT)
        self.tracker = MarkerTracker(self.scene.camera.intrinsics(), DEFAULT_LAYOUT, axes=tuple(axes))
        self.last_reason: str | None = None

    def measure(self) -> list[float] | None:
        """The tracker's pose of the plant's current state, or None (the reason in :attr:`last_reason`)."""
        bgr = np.ascontiguousarray(self.scene.render()[:, :, ::-1])
        res = self.tracker.estimate(bgr)
        self.last_reason = None if res.ok else f"{res.reason}: {res.detail}"
        return None if not res.ok else [float(v) for v in res.pose]

    def close(self) -> None:
        self.scene.close()


class Twin:
    """Emulator + plant + pose stream (see the module docstring).

    Parameters
    ----------
    hand : HandConfig
        Its servos (IDs, transmission) and its planner config's action set.
    emulator : ServoEmulator
    plant : Plant
        Reset here (with its own generator).
    udp_port : int
        Where the pose datagrams go.
    period_s : float
        Stream period.
    host : str
    threaded : bool
        Run the plant in a worker thread, with the servos frozen while it moves (slow plants).
    camera : callable, optional
        ``camera(plant) -> CameraView``-like object with ``measure()`` and ``close()``, built in
        the worker thread (needs ``threaded``): the stream sends its estimates instead of the truth.
    log : callable, optional
        ``log(line)`` for events (a refused motion, a rejected frame); default: stderr.
    delay_s : float
        Latency of the stream: each pose is stamped when measured and sent ``delay_s`` later.
    """

    def __init__(self, hand, emulator, plant, udp_port: int, period_s: float = 0.01, host: str = "127.0.0.1",
                 threaded: bool = False, camera=None, log=None, delay_s: float = 0.0):
        from .hardware.motors import ReferenceFollower
        from .hardware.pose import UdpPoseSender, load_key

        if camera is not None and not threaded:
            raise ConfigError("camera", "on", "a camera view needs the threaded twin")
        self.hand = hand
        self.emulator = emulator
        self.follower = ReferenceFollower(plant, hand.planner)
        key_file = hand.pose_source.key_file
        self.sender = UdpPoseSender(host, udp_port, key=load_key(key_file) if key_file else None)
        self.period_s = period_s
        self.threaded = threaded
        self._camera_factory = camera
        self.view = None
        self.log = log or (lambda line: print(line, file=sys.stderr, flush=True))
        self.stall = False
        self.nan = False
        self.jump = 0.0
        self.delay_s = float(delay_s)
        self.sent = 0
        self.errors: list[str] = []
        self.lost = False
        self._published: list[float] | None = None if camera is not None else self.follower.pose
        self._pose_lock = threading.Lock()
        self._cv = threading.Condition()
        self._pending = None
        self._ready = threading.Event()
        self._stop = threading.Event()
        self._stream_thread = threading.Thread(target=self._stream, name="twin-pose-stream", daemon=True)
        self._worker = threading.Thread(target=self._work, name="twin-plant", daemon=True) if threaded else None
        emulator.on_goal = self._on_goal

    # ------------------------------------------------------------------ the servos drive the plant

    def _refs(self) -> list[float]:
        goals = self.emulator.goals()
        return [s.ticks_to_deg(goals[s.id]) for s in self.hand.servos]

    def _on_goal(self, changed: dict[int, int]) -> None:
        refs = self._refs()
        if not self.threaded:
            pose = self._move(refs)
            with self._pose_lock:
                self._published = pose
            return
        with self._cv:
            self.emulator.freeze(True)
            self._pending = refs
            self._cv.notify_all()

    def _move(self, refs) -> list[float] | None:
        """Drive the plant to ``refs``; its new pose (or the camera's), or None once the object is lost."""
        from .errors import PlantError

        if self.lost:
            return None
        try:
            with self.follower.lock:
                self.follower.action_for(refs)
        except PlantError as exc:  # not an action of the plant: it stays where it is
            self.errors.append(str(exc))
            self.log(f"twin: {exc}; the plant does not move")
            return self._published
        try:
            self.follower.set_references(refs)
        except Exception as exc:  # a refused motion (a lost grasp): recorded, the stream stops
            self.errors.append(str(exc))
            self.lost = True
            self.log(f"twin: the plant refused the motion to {np.round(refs, 3).tolist()}: {exc}; "
                     "no more poses (restart the twin to grasp again)")
            return None
        return self._measure()

    def _measure(self) -> list[float] | None:
        if self.view is None:
            return self.follower.pose
        pose = self.view.measure()
        if pose is None:
            self.log(f"twin: camera frame rejected ({self.view.last_reason})")
        return pose

    def _work(self) -> None:
        try:
            if self._camera_factory is not None:
                self.view = self._camera_factory(self.follower.plant)
                with self._pose_lock:
                    self._published = self._measure()
        except Exception as exc:
            self.errors.append(f"camera: {exc}")
        finally:
            self._ready.set()
        while True:
            with self._cv:
                while self._pending is None and not self._stop.is_set():
                    self._cv.wait(0.1)
                if self._stop.is_set():
                    break
                refs, self._pending = self._pending, None
            pose = self._move(refs)
            with self._pose_lock:
                self._published = pose
            sent = self.sent
            deadline = time.monotonic() + 10 * self.period_s + 0.05
            while pose is not None and self.sent < sent + 2 and time.monotonic() < deadline and not self._stop.is_set():
                time.sleep(self.period_s / 4)  # the new pose is out before the servos arrive
            with self._cv:
                if self._pending is None:
                    self.emulator.freeze(False)
        if self.view is not None:
            self.view.close()

    # ------------------------------------------------------------------ the pose stream

    def _stream(self) -> None:
        due: collections.deque = collections.deque()  # (send time, pose, stamp): the delayed datagrams
        while not self._stop.wait(self.period_s):
            now = time.monotonic()
            if not self.stall:
                with self._pose_lock:
                    pose = self._published
                if pose is not None:
                    pose = [float("nan")] * len(pose) if self.nan else [p + self.jump for p in pose]
                    due.append((now + self.delay_s, pose, time.time()))
            while due and due[0][0] <= now:
                _, pose, stamp = due.popleft()
                self.sender.send(pose, stamp=stamp)
                self.sent += 1

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> "Twin":
        if self._worker is not None:
            self._worker.start()
            self._ready.wait()
            if self.errors:
                self.stop()
                raise ConfigError("--camera", "on", self.errors[0])
        self._stream_thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        with self._cv:
            self._cv.notify_all()
        for t in (self._stream_thread, self._worker):
            if t is not None and t.is_alive():
                t.join(timeout=5.0)
        self.sender.close()

    def __enter__(self) -> "Twin":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def plant_config(hand, cfg=None, kind: str | None = None):
    """The twin's plant config: ``cfg`` (default the hand's planner config), of plant kind ``kind``.

    ``cfg`` may differ from the hand's planner config in what the plant is (its true table, noise,
    options), never in the action set or the pose axes the hand's servos and pose stream carry.
    """
    from .problem import PlantSpec

    base = hand.planner if cfg is None else cfg
    if cfg is not None:
        a, b = hand.planner.actions, cfg.actions
        if a.motors != b.motors or a.sigma.shape != b.sigma.shape or not np.allclose(a.increments, b.increments):
            raise ConfigError("--config", cfg.name, "has another action set than the hand's planner config "
                              "(the twin's servos execute the hand's actions)")
        if tuple(cfg.effects.axes) != tuple(hand.planner.effects.axes):
            raise ConfigError("--config", cfg.name, f"has pose axes {list(cfg.effects.axes)}, the hand's planner "
                              f"{list(hand.planner.effects.axes)}")
    if kind is not None and kind != base.plant.kind:  # another kind: the config's options are not its own
        base = base.replace(plant=PlantSpec(kind=kind, effect_error=base.plant.effect_error,
                                            noise_sd=base.plant.noise_sd))
    return base


def serve(hand, pcfg, seed: int = 0, camera: bool = False, period_s: float = 0.01, out=sys.stdout) -> int:
    """Run a twin of ``hand`` with the plant of config ``pcfg`` until SIGINT or SIGTERM (``postgrasp twin``).

    Prints one JSON line ``{"port": PTY, "pose_port": P}`` on ``out`` once the twin is ready.

    Raises
    ------
    ConfigError
        The hand config has no Dynamixel servos or no UDP pose source, ``camera`` without the
        MuJoCo plant (see :func:`plant_config` for ``pcfg``).
    """
    from .hardware.emulator import ServoEmulator, start_positions
    from .plants import make_plant

    if hand.motors.backend != "dynamixel" or not hand.servos:
        raise ConfigError("--hand motors.backend", hand.motors.backend,
                          'the twin emulates Dynamixel servos: needs backend = "dynamixel" and [[motors.servo]]')
    if hand.pose_source.kind != "udp":
        raise ConfigError("--hand pose_source.kind", hand.pose_source.kind,
                          'the twin streams poses over UDP: needs kind = "udp"')
    if camera and pcfg.plant.kind != "mujoco":
        raise ConfigError("--camera", pcfg.plant.kind, "renders the MuJoCo hand: needs --plant mujoco")
    if camera:
        from .plants.mujoco.render import choose_gl

        choose_gl()  # before MuJoCo is imported
    plant = make_plant(pcfg, seed=seed)
    slow = pcfg.plant.kind != "table"
    view = None
    if camera:
        def view(p):
            return CameraView(p, pcfg.effects.axes)
    stop = threading.Event()
    got: list[int] = []

    def handler(signum, frame):
        got.append(signum)
        stop.set()

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    emu = ServoEmulator([s.id for s in hand.servos], start_positions(hand), baudrate=hand.motors.baudrate)
    twin = None
    try:
        emu.start()
        twin = Twin(hand, emu, plant, hand.pose_source.port, period_s=period_s, host=hand.pose_source.host,
                    threaded=slow, camera=view).start()
        print(json.dumps({"port": emu.port, "pose_port": hand.pose_source.port}), file=out, flush=True)
        source = "camera estimate" if camera else "true pose"
        print(f"# twin of {hand.name}: {pcfg.plant.kind} plant (seed {seed}), servos "
              f"{[s.id for s in hand.servos]} on {emu.port}, {source} to {hand.pose_source.host}:"
              f"{hand.pose_source.port} every {period_s * 1000:g} ms; SIGINT or SIGTERM stops it",
              file=sys.stderr, flush=True)
        while not stop.wait(0.2):
            pass
    finally:
        if twin is not None:
            twin.stop()
        emu.stop()
        for s, h in old.items():
            signal.signal(s, h)
    name = signal.Signals(got[0]).name if got else "stop"
    print(f"# twin: {name} received; stopped ({twin.sent if twin else 0} poses sent)", file=sys.stderr, flush=True)
    return 0
