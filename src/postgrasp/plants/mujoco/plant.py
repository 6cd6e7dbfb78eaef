"""The MuJoCo hand as a :class:`~postgrasp.plants.base.Plant`.

MuJoCo is imported here and only here (and in the renderer), so that
``import postgrasp`` stays light.  Everything crossing this module's
boundary is in degrees (poses, references) except the physical diagnostics,
which carry their unit in their name (newtons, seconds, millimetres).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ...errors import ConfigError, PlantError
from ...problem import Config, MotorRange
from ..base import Observation, SeedLike, make_rng
from .model import FINGERS, HandParams, build_mjcf

__all__ = ["MujocoPlant", "PlantState", "AXES3"]

#: The three angles of the object's orientation relative to the reference grasp (degrees):
#: rotation-vector components about palm x (tilt: the object leans toward the thumb or the
#: fingers), palm z (in-plane rotation, in the plane of the palm) and palm y (twist about the
#: thumb-finger grasp axis).
AXES3 = ("tilt", "rotation", "twist")
_AXIS_INDEX = {"tilt": 0, "rotation": 2, "twist": 1}  # world axis of each angle

#: MuJoCo's warnings in this process, the latest last (at most 100 kept).  MuJoCo's default handler prints
#: each one and appends it to MUJOCO_LOG.TXT in the working directory; the plant installs
#: :func:`keep_warning` instead and detects an unstable simulation itself (:meth:`MujocoPlant.apply`).
WARNINGS: list[str] = []


def keep_warning(message: str) -> None:
    """MuJoCo's user warning handler: keep the message (no print, no MUJOCO_LOG.TXT)."""
    WARNINGS.append(str(message).strip())
    del WARNINGS[:-100]


#: A finger is "in contact" when its normal force on the object exceeds this (N).
CONTACT_FORCE = 0.02

#: Established grasps of this process, by model and parameters: a new plant of the same hand restores one
#: instead of closing the hand again (the establishing is deterministic, so the grasp is the same to the bit;
#: it saves about 50 ms per plant, i.e. per trial of a study).  At most 8 kept.
_GRASPS: dict[tuple, tuple] = {}



def _on_threads(workers: list, n: int, run) -> None:
    """``run(worker, indices)`` for jobs 0..n−1 dealt round-robin to ``workers``, one thread each."""
    import threading

    jobs = [threading.Thread(target=run, args=(w, range(k, n, len(workers)))) for k, w in enumerate(workers)]
    for j in jobs:
        j.start()
    for j in jobs:
        j.join()


def _copy_measure(m: tuple) -> tuple:
    """A measurement whose info dict can be completed (noise) without touching the stored one."""
    info, refs = m
    return dict(info), refs


@dataclass(frozen=True)
class PlantState:
    """A snapshot of the plant (physics state, references, step counter, last observation)."""

    physics: np.ndarray
    refs: np.ndarray
    steps: int
    obs: Observation


class MujocoPlant:
    """A tendon-driven underactuated five-finger hand holding an object.

    ``reset()`` closes the hand on the object at the initial references
    (in zero gravity, then ramps gravity in), settles, and takes the settled
    object pose as the reference pose s = 0.  ``apply(a)`` ramps the motor
    references by ``step * sigma[a]`` over ``ramp_time``, settles (pose
    windows of ``settle_window`` s whose change stays below ``settle_tol``
    degrees), and returns the observation.

    Parameters
    ----------
    params : HandParams
        The model.
    initial_refs : array_like, shape (5,)
        Motor references at the grasp, degrees.
    increments : array_like, shape (A, 5)
        Increment of each action, degrees.
    axes : sequence of str
        Pose axes reported as ``Observation.pose`` (a prefix-free selection of
        ``("tilt", "rotation", "twist")``).
    lower, upper : float
        Motor-reference range, degrees.
    noise_sd : float
        Standard deviation of the observation noise on each angle, degrees.
    seed : int, SeedSequence, Generator or None
    """

    info_keys: ClassVar[frozenset[str]] = frozenset({
        "step", "angles", "angles_observed", "axes3", "tension", "normal_force", "in_contact", "fingers_in_contact",
        "palm_contact", "displacement_mm", "displacement", "margin", "friction_use", "settle_time", "settle_timeout",
        "sim_time"})

    def __init__(
        self,
        params: HandParams | None = None,
        initial_refs=(45.0,) * 5,
        increments=None,
        axes=("tilt", "rotation"),
        lower: float = 0.0,
        upper: float = 90.0,
        noise_sd: float = 0.1,
        seed: SeedLike = None,
    ):
        import mujoco

        mujoco.set_mju_user_warning(keep_warning)
        self._mj = mujoco
        self.params = params if params is not None else HandParams()
        self.refs0 = np.asarray(initial_refs, dtype=float).reshape(5)
        if increments is None:
            from ...presets import PAPER_SIGMA

            increments = 3.0 * PAPER_SIGMA
        self.increments = np.asarray(increments, dtype=float)
        if self.increments.ndim != 2 or self.increments.shape[1] != 5:
            raise ConfigError("actions.sigma", self.increments.tolist(), "the MuJoCo hand has 5 motors (thumb, index, middle, ring, pinky)")
        for a in axes:
            if a not in _AXIS_INDEX:
                raise ConfigError("effects.axes", list(axes), f"the MuJoCo hand reports {', '.join(AXES3)}")
        self.axes = tuple(axes)
        self._sel = np.array([AXES3.index(a) for a in self.axes], dtype=int)
        self.lower, self.upper = float(lower), float(upper)
        # The plant's motor range (its margin is the planner's business: any valid value).
        self.motor_range = MotorRange(self.lower, self.upper, self.refs0, margin=(self.upper - self.lower) / 2)
        self.noise_sd = float(noise_sd)
        self.rng = make_rng(seed)
        self.xml = build_mjcf(self.params, self.refs0)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self._obj = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "object")
        self._obj_geom = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "object")
        self._palm_geom = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "palm")
        jnt = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, "object")
        self._qadr = int(self.model.jnt_qposadr[jnt])
        # geom -> finger index (or -1)
        self._geom_finger = np.full(self.model.ngeom, -1, dtype=int)
        for g in range(self.model.ngeom):
            name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
            head = name.split("_")[0]
            if head in FINGERS and name != head:
                self._geom_finger[g] = FINGERS.index(head)
        self._sig = mujoco.mjtState.mjSTATE_INTEGRATION
        self._state_size = mujoco.mj_stateSize(self.model, self._sig)
        self._mass0 = float(self.model.body_mass[self._obj])
        self._gravity = self.model.opt.gravity.copy()
        self._f6 = np.zeros(6)
        self.refs = self.refs0.copy()
        self.steps = 0
        self._grasp: PlantState | None = None
        self._qref: np.ndarray | None = None
        self._qref_conj = np.array([1.0, 0.0, 0.0, 0.0])
        self._xref = np.zeros(3)
        self._last: Observation | None = None
        self._settle_time = 0.0
        self._timeout = False

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_config(cls, cfg: Config, seed: SeedLike = None) -> "MujocoPlant":
        """The plant of a config: hand parameters from ``cfg.plant.options``.

        The action set must have 5 motors; the pose axes are the config's
        ``effects.axes`` (tilt, or tilt and rotation); the observation noise
        is ``cfg.plant.noise_sd``.
        """
        params = HandParams.from_options(cfg.plant.options)
        if cfg.actions.n_motors != 5:
            raise ConfigError("actions.sigma", cfg.actions.sigma.tolist(), "the MuJoCo hand has 5 motors (thumb, index, middle, ring, pinky)")
        return cls(
            params,
            initial_refs=cfg.motors.initial,
            increments=cfg.actions.increments,
            axes=cfg.effects.axes,
            lower=cfg.motors.lower,
            upper=cfg.motors.upper,
            noise_sd=cfg.plant.noise_sd,
            seed=seed,
        )

    # ------------------------------------------------------------------ physics helpers

    def _ctrl(self, refs_deg: np.ndarray) -> np.ndarray:
        p = self.params
        r = np.asarray(p.spool_radius)
        return r * np.radians(refs_deg) - np.asarray(p.tendon_offset)

    def _bad_count(self) -> int:
        w = self._mj.mjtWarning
        return sum(int(self.data.warning[k].number) for k in (w.mjWARN_BADQACC, w.mjWARN_BADQVEL, w.mjWARN_BADQPOS))

    def _step(self, n: int) -> None:
        self._mj.mj_step(self.model, self.data, int(n))

    def _angles_raw(self) -> np.ndarray:
        """World-frame rotation vector of the object relative to the reference, degrees (x, y, z)."""
        q = self._quat()
        if self._qref is None:
            return np.zeros(3)
        qr = np.zeros(4)
        self._mj.mju_mulQuat(qr, q, self._qref_conj)
        if qr[0] < 0:
            qr = -qr
        v = np.zeros(3)
        self._mj.mju_quat2Vel(v, qr, 1.0)
        return np.degrees(v)

    def _pos(self) -> np.ndarray:
        return self.data.qpos[self._qadr : self._qadr + 3].copy()

    def _quat(self) -> np.ndarray:
        q = self.data.qpos[self._qadr + 3 : self._qadr + 7].copy()
        return q / np.linalg.norm(q)

    def angles(self) -> np.ndarray:
        """True (noise-free) tilt, rotation, twist in degrees."""
        v = self._angles_raw()
        return np.array([v[0], v[2], v[1]])

    def contact_forces(self) -> tuple[np.ndarray, bool]:
        """Normal force of each finger on the object (N), and whether the object touches the palm."""
        forces, _, palm = self._contacts()
        return forces, palm

    def _contacts(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """Per finger: total normal force (N) and friction use (the largest |f_t| / (mu f_n) of its
        contacts carrying more than CONTACT_FORCE); and palm contact."""
        m, d = self.model, self.data
        normal = np.zeros(5)
        use = np.zeros(5)
        palm = False
        f6 = self._f6
        for c in range(d.ncon):
            con = d.contact[c]
            g1, g2 = con.geom1, con.geom2
            if g1 == self._obj_geom:
                other = g2
            elif g2 == self._obj_geom:
                other = g1
            else:
                continue
            if other == self._palm_geom:
                palm = True
                continue
            i = self._geom_finger[other]
            if i >= 0:
                self._mj.mj_contactForce(m, d, c, f6)
                normal[i] += f6[0]
                if f6[0] > CONTACT_FORCE:
                    mu = float(con.friction[0])
                    use[i] = max(use[i], math.hypot(f6[1], f6[2]) / (mu * f6[0]))
        return normal, use, palm

    def _ramp(self, start: np.ndarray, end: np.ndarray, duration: float, chunk: int = 4) -> None:
        n = max(1, int(round(duration / self.params.timestep)))
        c0, c1 = self._ctrl(start), self._ctrl(end)
        k = 0
        while k < n:
            kk = min(n, k + chunk)
            self.data.ctrl[:] = c0 + (c1 - c0) * (kk / n)
            self._step(kk - k)
            k = kk

    def _settle(self) -> tuple[float, bool]:
        p = self.params
        win = max(1, int(round(p.settle_window / p.timestep)))
        tmin, tmax = p.settle_min, p.settle_max
        t = 0.0
        quiet = 0
        prev = self._angles_raw()
        while True:
            self._step(win)
            t += win * p.timestep
            cur = self._angles_raw()
            quiet = quiet + 1 if np.max(np.abs(cur - prev)) < p.settle_tol else 0
            if t >= tmin - 1e-12 and quiet >= p.settle_windows:
                return t, False
            if t >= tmax - 1e-12:
                return t, True
            prev = cur

    def _establish(self) -> None:
        """Close on the object in zero gravity, ramp gravity in, settle; the result is the reference grasp."""
        mj, m, d, p = self._mj, self.model, self.data, self.params
        mj.mj_resetData(m, d)
        self._qref = None
        m.opt.gravity[:] = 0.0
        self._ramp(np.zeros(5), self.refs0, 0.8 * p.close_time)
        self._step(int(round(0.2 * p.close_time / p.timestep)))
        n = int(round(0.2 / p.timestep))
        for k in range(0, n, 10):
            m.opt.gravity[:] = self._gravity * min(1.0, (k + 10) / n)
            self._step(10)
        m.opt.gravity[:] = self._gravity
        self._step(int(round(1.0 / p.timestep)))
        self._qref = None
        self._xref = self._pos()
        t, timeout = self._settle_from_scratch()
        self._xref = self._pos()
        q = self._quat()
        self._qref = q
        self._qref_conj = np.array([q[0], -q[1], -q[2], -q[3]])
        forces, palm = self.contact_forces()
        if np.count_nonzero(forces > CONTACT_FORCE) < 2 or palm:
            raise PlantError(
                f"no grasp: the hand did not hold the object at references {self.refs0.tolist()} "
                f"(finger normal forces {np.round(forces, 3).tolist()} N, palm contact {palm})"
            )
        self.refs = self.refs0.copy()
        self.steps = 0
        self._settle_time, self._timeout = t, timeout
        self._last = self._observe(draw=True)
        self._grasp = self.save_state()

    def _grasp_key(self) -> tuple:
        return (self.xml, repr(self.params), self.refs0.tobytes())

    def _establish_or_reuse(self) -> None:
        """:meth:`_establish`, or the same grasp established earlier in this process by a plant of the same hand."""
        if float(self.model.body_mass[self._obj]) != self._mass0:  # a payload set before the first reset
            self._establish()
            return
        key = self._grasp_key()
        cached = _GRASPS.get(key)
        if cached is None:
            self._establish()
            _GRASPS[key] = (self._grasp.physics, self._xref, self._qref, self._qref_conj, self._settle_time,
                            self._timeout)
            while len(_GRASPS) > 8:
                _GRASPS.pop(next(iter(_GRASPS)))
            return
        physics, self._xref, self._qref, self._qref_conj, self._settle_time, self._timeout = cached
        self.restore_state(PlantState(physics, self.refs0.copy(), 0, None))
        self._last = self._observe(draw=True)  # the draw _establish makes: the noise stream stays the same
        self._grasp = self.save_state()

    def _settle_from_scratch(self) -> tuple[float, bool]:
        # Settle on the orientation itself (no reference yet): compare quaternions window to window.
        p = self.params
        win = max(1, int(round(p.settle_window / p.timestep)))
        t = 0.0
        quiet = 0
        prev = self._quat()
        while True:
            self._step(win)
            t += win * p.timestep
            cur = self._quat()
            change = 2 * math.degrees(math.acos(min(1.0, abs(float(np.dot(cur, prev))))))
            quiet = quiet + 1 if change < p.settle_tol else 0
            if t >= p.settle_min and quiet >= p.settle_windows:
                return t, False
            if t >= 2 * p.settle_max:
                return t, True
            prev = cur

    # ------------------------------------------------------------------ observation

    def _observe(self, draw: bool) -> Observation:
        return self._with_noise(self._measure(), self._draw() if draw else np.zeros(3))

    def _with_noise(self, measured: tuple, noise: np.ndarray) -> Observation:
        """The observation of a :meth:`_measure` with the observation noise ``noise`` (3,) added."""
        info, refs = measured
        seen = info["angles"] + noise
        info["angles_observed"] = seen
        return Observation(seen[self._sel].copy(), refs, info)

    def _measure(self) -> tuple[dict, np.ndarray]:
        """Everything an observation reports but the noise: ``(info, references)``."""
        p = self.params
        ang = self.angles()
        forces, use, palm = self._contacts()
        in_contact = forces > CONTACT_FORCE
        disp = (self._pos() - self._xref) * 1000.0
        mass = float(self.model.body_mass[self._obj])
        weight = mass * float(np.linalg.norm(self._gravity))
        mu = float(p.friction[0])
        load = mu * float(forces.sum()) / weight - 1.0 if weight > 0 else float("inf")
        # Grasp margin: by how much (as a fraction) the payload could rise before the friction the
        # fingers' normal forces can supply, mu * sum(f_n), no longer carries the weight; -1 without a
        # grasp (palm contact, thumb or all but one finger out of contact).  Checked against real
        # payload increases in docs/mujoco.md: a conservative predictor within a factor of about 1.5.
        if palm or not in_contact[0] or np.count_nonzero(in_contact) < 2:
            margin = -1.0
        else:
            margin = float(load)
        info = {
            "step": self.steps,
            "angles": ang,
            "angles_observed": None,  # set by _with_noise
            "axes3": AXES3,
            "tension": self.data.actuator_force.copy(),
            "normal_force": forces,
            "in_contact": in_contact,
            "fingers_in_contact": int(np.count_nonzero(in_contact)),
            "palm_contact": bool(palm),
            "displacement_mm": disp,
            "displacement": float(np.linalg.norm(disp)),
            "margin": float(margin),
            "friction_use": use,
            "settle_time": float(self._settle_time),
            "settle_timeout": bool(self._timeout),
            "sim_time": float(self.data.time),
        }
        return info, self.refs.copy()

    # ------------------------------------------------------------------ Plant protocol

    def reset(self, seed: SeedLike = None) -> Observation:
        """Restore the reference grasp (established once, on the first reset) and observe it."""
        if seed is not None:
            self.rng = make_rng(seed)
        if self._grasp is None:
            self._establish_or_reuse()
        self.restore_state(self._grasp)
        self.model.body_mass[self._obj] = self._mass0
        self._last = self._observe(draw=True)
        return self._last

    def observe(self) -> Observation:
        """The last observation (the noise is drawn once per reset or action)."""
        if self._last is None:
            return self.reset()
        return self._last

    def apply(self, action: int) -> Observation:
        """Ramp the references by the action's increment, settle, observe.

        Raises
        ------
        PlantError
            A bad action index, references leaving the motor range, or a
            dropped object (moved more than ``drop_distance`` from the
            reference grasp, or the thumb or all fingers out of contact).
        """
        A = self.increments.shape[0]
        if isinstance(action, bool) or not isinstance(action, (int, np.integer)) or not 0 <= action < A:
            raise PlantError(f"action = {action!r}: must be an action index in 0..{A - 1}")
        return self._move(self.increments[action], f"action = {action}", f"action {action}")

    def apply_increment(self, delta) -> Observation:
        """Ramp the references by any increment ``delta`` (5,) degrees, settle, observe
        (the :class:`~postgrasp.plants.base.ContinuousPlant` capability; errors as :meth:`apply`)."""
        d = np.asarray(delta, dtype=float).reshape(-1)
        if d.shape != (5,) or not np.all(np.isfinite(d)):
            raise PlantError(f"delta = {np.asarray(delta).tolist()}: must be 5 finite reference increments")
        return self._move(d, f"delta = {d.tolist()}", "a reference increment")

    def _move(self, increment: np.ndarray, field: str, action: str) -> Observation:
        if self._grasp is None:
            self.reset()
        self._move_physics(increment, field, action)
        self._last = self._observe(draw=True)
        self._check_grasp(self._last, action)
        return self._last

    def _move_physics(self, increment: np.ndarray, field: str, action: str) -> None:
        """Ramp and settle (no observation); PlantError for references out of range or an unstable step."""
        new = self.refs + increment
        if not self.motor_range.contains(new):
            raise PlantError(
                f"{field}: would move the motor references to {new.tolist()}, "
                f"outside [{self.lower:g}, {self.upper:g}]"
            )
        bad0 = self._bad_count()
        self._ramp(self.refs, new, self.params.ramp_time)
        self.refs = new
        self._settle_time, self._timeout = self._settle()
        if self._bad_count() > bad0 or not np.all(np.isfinite(self.data.qpos)):
            raise PlantError(f"the simulation became unstable during {action} at step {self.steps + 1}; reset the plant")
        self.steps += 1

    def _grasp_lost(self, info: dict) -> bool:
        """The object moved more than ``drop_distance``, or the thumb or all but one finger let go."""
        return bool(info["displacement"] > 1000 * self.params.drop_distance or not info["in_contact"][0]
                    or info["fingers_in_contact"] < 2)

    def _check_grasp(self, obs: Observation, action: str) -> None:
        info = obs.info
        if self._grasp_lost(info):
            raise PlantError(
                f"grasp lost after {action} at step {info['step']}: object moved {info['displacement']:.1f} mm, "
                f"finger normal forces {np.round(info['normal_force'], 3).tolist()} N"
            )

    def probe(self, state: PlantState, actions, threads: int = 2) -> list:
        """Each of ``actions`` applied once from ``state``: what ``restore_state(state)`` then
        ``apply(a)`` gives for each ``a`` in turn, to the bit, the observation noise drawn in the
        same order, with the physics of the probes on ``threads`` threads (one ``MjData`` each;
        MuJoCo steps without holding the GIL).

        Returns, per action, its :class:`Observation` or the :class:`PlantError` that ``apply``
        would raise.  The plant is left at ``state``.
        """
        acts = [int(a) for a in actions]
        A = self.increments.shape[0]
        for a in acts:
            if not 0 <= a < A:
                raise PlantError(f"action = {a!r}: must be an action index in 0..{A - 1}")
        workers = self._workers(max(1, min(int(threads), len(acts))))
        measured: list = [None] * len(acts)

        def run(w, idx):
            for i in idx:
                w.restore_state(state)
                try:
                    w._move_physics(self.increments[acts[i]], f"action = {acts[i]}", f"action {acts[i]}")
                    measured[i] = w._measure()
                except PlantError as exc:
                    measured[i] = exc

        _on_threads(workers, len(acts), run)
        out = []
        for a, m in zip(acts, measured):  # the noise in the order apply() would draw it
            if isinstance(m, PlantError):
                out.append(m)
                continue
            obs = self._with_noise(m, self._draw())
            try:
                self._check_grasp(obs, f"action {a}")
                out.append(obs)
            except PlantError as exc:
                out.append(exc)
        self.restore_state(state)
        return out

    def walk_physics(self, walks, threads: int = 2) -> list:
        """The physics of each walk of ``walks`` (action sequences) from the reset grasp, on threads.

        Nothing is observed and no noise is drawn: :meth:`replay` turns one result into what
        ``reset()`` then ``apply(a)`` for each ``a`` would have given, to the bit (calibration's
        start states, :func:`~postgrasp.calibration.calibrate`).
        """
        if self._grasp is None:
            self.reset()
        self.model.body_mass[self._obj] = self._mass0  # as reset() sets it
        seqs = [[int(a) for a in w] for w in walks]
        workers = self._workers(max(1, min(int(threads), len(seqs))))
        out: list = [None] * len(seqs)

        def run(w, idx):
            for i in idx:
                w.restore_state(self._grasp)
                steps = [w._measure()]
                fail = None
                for a in seqs[i]:
                    try:
                        w._move_physics(self.increments[a], f"action = {a}", f"action {a}")
                    except PlantError as exc:  # before an observation: nothing drawn
                        fail = exc
                        break
                    steps.append(w._measure())
                    if w._grasp_lost(steps[-1][0]):
                        break  # replay() draws its noise and raises the grasp-lost error
                out[i] = (seqs[i], steps, fail, w.save_state())

        _on_threads(workers, len(seqs), run)
        return out

    def replay(self, walk) -> tuple[Observation, PlantState]:
        """What ``reset()`` and then ``apply(a)`` for each action of a :meth:`walk_physics` result give:
        the last observation (the noise drawn in the same order) and ``save_state()`` at the walk's end,
        or the same PlantError if the walk failed; the plant is left at the walk's end."""
        seq, steps, fail, end = walk
        obs = self._with_noise(_copy_measure(steps[0]), self._draw())  # the reset's observation
        self.restore_state(self._grasp)
        self._last = obs
        for a, m in zip(seq, steps[1:]):
            obs = self._with_noise(_copy_measure(m), self._draw())
            self._check_grasp(obs, f"action {a}")
        if fail is not None:
            raise fail
        state = PlantState(end.physics, end.refs, end.steps, obs)
        self.restore_state(state)
        return obs, state

    def _draw(self) -> np.ndarray:
        return self.rng.normal(0.0, self.noise_sd, size=3) if self.noise_sd > 0 else np.zeros(3)

    def _workers(self, n: int) -> list["MujocoPlant"]:
        """``n`` copies of this plant sharing its model, each with its own ``MjData`` (kept for reuse)."""
        pool = self.__dict__.setdefault("_pool", [])
        while len(pool) < n:
            w = copy.copy(self)
            w.data = self._mj.MjData(self.model)
            w._f6 = np.zeros(6)
            w.__dict__.pop("_pool", None)
            pool.append(w)
        for w in pool[:n]:  # what the grasp and the reference frame are now
            w._grasp, w._qref, w._qref_conj, w._xref = self._grasp, self._qref, self._qref_conj, self._xref
        return pool[:n]

    # ------------------------------------------------------------------ extras

    def save_state(self) -> PlantState:
        """A snapshot to :meth:`restore_state` later (calibration from many start states)."""
        buf = np.empty(self._state_size)
        self._mj.mj_getState(self.model, self.data, buf, self._sig)
        return PlantState(buf, self.refs.copy(), self.steps, self._last)

    def restore_state(self, state: PlantState) -> None:
        """Return exactly to a snapshot taken by :meth:`save_state`."""
        self._mj.mj_setState(self.model, self.data, state.physics, self._sig)
        self.data.ctrl[:] = self._ctrl(state.refs)
        self._mj.mj_forward(self.model, self.data)
        self.refs = state.refs.copy()
        self.steps = state.steps
        self._last = state.obs

    def set_payload(self, scale: float) -> None:
        """Scale the object's mass (1.0 = nominal); takes effect from the next step."""
        if not scale > 0:
            raise ConfigError("payload", scale, "must be > 0")
        self.model.body_mass[self._obj] = self._mass0 * float(scale)

    def hold(self, seconds: float) -> Observation:
        """Simulate at constant references for ``seconds`` and observe (drift tests)."""
        self._step(int(round(seconds / self.params.timestep)))
        self._last = self._observe(draw=True)
        return self._last

    def grasp_qpos(self) -> np.ndarray:
        """qpos of the reference grasp (for a keyframe in the exported model)."""
        if self._grasp is None:
            self.reset()
        cur = self.save_state()
        self.restore_state(self._grasp)
        q = self.data.qpos.copy()
        self.restore_state(cur)
        return q
