"""The simulated race world: PyBullet arena, gates, scenery and the quadrotor.

:class:`World` owns one PyBullet client (given or created) and steps the
quadrotor at the physics rate: each step reads the rigid-body state, runs the
body-rate controller and motor model of :mod:`bulletrace.sim.quadrotor`, applies the
resulting wrench and advances PyBullet. Events (gates, collisions, lap) are
collected into a :class:`bulletrace.sim.race.StepInfo`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as pb

from bulletrace.config import ConfigError
from bulletrace.geometry import GRAVITY, quat_from_pybullet, quat_from_yaw, quat_to_pybullet, quat_to_rot
from bulletrace.sim.camera import Camera, CameraConfig, load_egl
from bulletrace.sim.quadrotor import QuadrotorConfig, RateController, quat_wxyz_to_rot_list
from bulletrace.sim.race import RaceMonitor, StepInfo
from bulletrace.sim.room import room_faces
from bulletrace.sim.scenery import build_gates, build_scenery
from bulletrace.sim.track import WORLDS_DIR, Track, load_track
from bulletrace.types import checked_command


@dataclass
class WorldConfig:
    """Simulation settings. ``camera: null`` in YAML disables the FPV camera."""

    physics_hz: float = 500.0
    quadrotor: QuadrotorConfig = field(default_factory=QuadrotorConfig)
    camera: CameraConfig | None = field(default_factory=CameraConfig)

    def validate(self, source: str, prefix: str) -> None:
        """ConfigError naming ``source`` and the field for the first setting out of range."""
        if not (MIN_PHYSICS_HZ <= self.physics_hz <= MAX_PHYSICS_HZ):
            raise ConfigError(source, prefix + "physics_hz", f"a physics rate in [{MIN_PHYSICS_HZ:g}, "
                              f"{MAX_PHYSICS_HZ:g}] Hz", self.physics_hz)
        self.quadrotor.validate(source, prefix + "quadrotor.")
        if self.camera is not None:
            self.camera.validate(source, prefix + "camera.")


@dataclass
class QuadState:
    """Rigid-body state: p (world, m), q (w, x, y, z) body->world, v (world, m/s), omega (body, rad/s)."""

    p: np.ndarray
    q: np.ndarray
    v: np.ndarray
    omega: np.ndarray

    def as_array(self) -> np.ndarray:
        """(13,) = p, q, v, ω."""
        return np.concatenate([self.p, self.q, self.v, self.omega])

    @classmethod
    def from_array(cls, x: np.ndarray, what: str = "state") -> QuadState:
        """State from a (13,) array p, q, v, ω; a ValueError naming ``what`` if it is not one."""
        try:
            x = np.asarray(x, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{what}: expected 13 numbers (p, q, v, ω), got {x!r}") from None
        if x.shape != (13,):
            raise ValueError(f"{what}: expected 13 numbers (p, q, v, ω), got shape {x.shape}")
        return cls(x[0:3].copy(), x[3:7].copy(), x[7:10].copy(), x[10:13].copy())

    @classmethod
    def hover(cls, p, yaw: float = 0.0, v=(0.0, 0.0, 0.0)) -> QuadState:
        """A state at ``p`` (world m) with heading ``yaw`` (rad), level, velocity ``v`` (m/s), no rotation."""
        return cls(np.asarray(p, dtype=float), quat_from_yaw(yaw), np.asarray(v, dtype=float), np.zeros(3))


_STATE_FIELDS = (("p", 3, "a position in m"), ("q", 4, "a quaternion (w, x, y, z)"),
                 ("v", 3, "a velocity in m/s"), ("omega", 3, "a body rate in rad/s"))


def _first_bad(a: np.ndarray) -> int:
    return int(np.flatnonzero(~np.isfinite(a))[0])


def checked_state(state: QuadState, what: str = "state") -> QuadState:
    """``state`` with float arrays of the right shapes, all finite, and a unit quaternion.

    A non-unit quaternion is normalised; a zero one, a wrong shape or a NaN / inf entry is a
    ValueError naming the field, e.g. ``state.q[2]: expected a finite number, got nan``.
    """
    if not isinstance(state, QuadState):
        raise TypeError(f"{what}: expected a QuadState, got {type(state).__name__}")
    out = {}
    for name, n, desc in _STATE_FIELDS:
        raw = getattr(state, name)
        try:
            a = np.asarray(raw, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{what}.{name}: expected {n} numbers ({desc}), got {raw!r}") from None
        if a.shape != (n,):
            raise ValueError(f"{what}.{name}: expected {n} numbers ({desc}), got shape {a.shape}")
        if not np.isfinite(a).all():
            i = _first_bad(a)
            raise ValueError(f"{what}.{name}[{i}]: expected a finite number, got {a[i]}")
        out[name] = a
    norm = float(np.linalg.norm(out["q"]))
    if not norm > 1e-9:
        raise ValueError(f"{what}.q: expected a non-zero quaternion (w, x, y, z), got {out['q'].tolist()}")
    if abs(norm - 1.0) > 1e-9:
        out["q"] = out["q"] / norm
    return QuadState(**out)


# A simulation clock beyond ~10^6 s loses the physics step: at 1e6 s a double resolves
# 1.2e-10 s, fine for 2 ms steps; at 1e308 s adding 2 ms changes nothing and time stops.
MAX_SIM_TIME = 1e6  # s
# Physics steps one step() call may hold a command for: 10^6 is 33 min at 500 Hz; a flight
# is a loop of short calls, and a call of 10^12 steps would run for months.
MAX_STEPS_PER_CALL = 1_000_000
MIN_PHYSICS_HZ, MAX_PHYSICS_HZ = 100.0, 10_000.0  # the rate controller and motor model need >= 100 Hz


def _checked_time(t, what: str = "t") -> float:
    try:
        t = float(t)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{what}: expected a finite time in s, got {t!r}") from None
    if not math.isfinite(t) or abs(t) > MAX_SIM_TIME:
        raise ValueError(f"{what}: expected a finite time within ±{MAX_SIM_TIME:g} s (the clock's resolution), got {t}")
    return t


class World:
    """PyBullet race world for one quadrotor on ``track``.

    Args:
        track: a :class:`Track` or a track name/path (``"flat"``).
        config: simulation settings.
        client: an existing, empty PyBullet client id (e.g. a GUI one); it is reset. By default
            a new DIRECT client is made (and closed by :meth:`close`).
    """

    def __init__(self, track: Track | str | Path = "flat", config: WorldConfig | None = None,
                 client: int | None = None):
        self.track = track if isinstance(track, Track) else load_track(track)
        self.cfg = config or WorldConfig()
        self.cfg.validate("<WorldConfig>", "")
        self._own_client = client is None
        if client is not None and pb.getNumBodies(physicsClientId=client) > 0:
            raise ValueError(f"PyBullet client {client} already has bodies: a World resets its client, "
                             "so give it a client of its own")
        self.client = pb.connect(pb.DIRECT) if client is None else client
        self.dt = 1.0 / self.cfg.physics_hz
        c = self.client
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0, 0, -GRAVITY, physicsClientId=c)
        pb.setTimeStep(self.dt, physicsClientId=c)
        pb.setPhysicsEngineParameter(numSubSteps=0, physicsClientId=c)
        cam = self.cfg.camera
        hardware = cam is not None and cam.renderer == "opengl" and load_egl(c)
        # The camera paints the floor and walls itself unless the hardware renderer draws them
        # or a GUI window shows the scene.
        gui = pb.getConnectionInfo(physicsClientId=c).get("connectionMethod") == pb.GUI
        painted_room = cam is not None and cam.room == "warp" and not hardware and not gui
        self.scenery = build_scenery(c, self.track, room_visuals=not painted_room)
        self.gate_ids = build_gates(c, self.track)
        qc = self.cfg.quadrotor
        self.quad = pb.loadURDF(str(WORLDS_DIR / "quadrotor.urdf"), [0, 0, 1], physicsClientId=c)
        pb.changeDynamics(self.quad, -1, mass=qc.mass, localInertiaDiagonal=list(qc.inertia),
                          linearDamping=0.0, angularDamping=0.0, physicsClientId=c)
        self._kind = {b: "gate" for b in self.gate_ids}
        self._kind.update({b: "floor" for b in self.scenery["floor"]})
        self._kind.update({b: "obstacle" for b in self.scenery["props"]})
        self.controller = RateController(qc, self.dt)
        self.race = RaceMonitor(self.track)
        room = room_faces(self.track) if painted_room else ()
        self.camera = Camera(c, cam, hardware, room=room) if cam is not None else None
        self._drag = tuple(qc.linear_drag)
        self.t = 0.0
        self.collision: str | None = None
        self.reset()

    # --- state -------------------------------------------------------------------------
    def reset(self, state: QuadState | None = None, t: float = 0.0) -> QuadState:
        """Place the drone (default: the track's start state, hovering) and clear events.

        Raises ValueError naming the field for a non-finite ``t`` or a state with a wrong
        shape, a NaN / inf entry or a zero quaternion (see :func:`checked_state`).
        """
        t = _checked_time(t)
        if state is None:
            tr = self.track
            state = QuadState.hover(tr.start_position, tr.start_yaw, tr.start_velocity)
        state = checked_state(state)
        r = quat_to_rot(state.q)
        pb.resetBasePositionAndOrientation(self.quad, state.p.tolist(), quat_to_pybullet(state.q),
                                           physicsClientId=self.client)
        pb.resetBaseVelocity(self.quad, state.v.tolist(), (r @ state.omega).tolist(), physicsClientId=self.client)
        self.controller.reset(hover=True)
        self.race.reset()
        self.t = t
        self.collision = None
        return self.state()

    def state(self) -> QuadState:
        """The current rigid-body state."""
        pos, orn = pb.getBasePositionAndOrientation(self.quad, physicsClientId=self.client)
        lin, ang = pb.getBaseVelocity(self.quad, physicsClientId=self.client)
        q = quat_from_pybullet(orn)
        return QuadState(np.array(pos), q, np.array(lin), quat_to_rot(q).T @ np.array(ang))

    # --- stepping ------------------------------------------------------------------------
    def step(self, command, n_steps: int = 1) -> StepInfo:
        """Hold ``command`` = (c m/s², ωx, ωy, ωz rad/s) for ``n_steps`` physics steps.

        Stops early at a collision or at the step that completes the lap (so the caller
        sees it on time; later calls fly on). Once a collision has happened the world no
        longer moves and every further call reports it.

        Raises ValueError for a command that is not 4 finite numbers (naming the entry,
        e.g. ``command[2]: expected a finite number, got nan``) or a negative ``n_steps``.
        Finite commands beyond the drone's range are clipped by the controller.
        """
        cmd = checked_command(command)
        if not (isinstance(n_steps, (int, np.integer)) and not isinstance(n_steps, bool)
                and 0 <= n_steps <= MAX_STEPS_PER_CALL):
            raise ValueError(f"n_steps: expected an integer in [0, {MAX_STEPS_PER_CALL}], got {n_steps!r}")
        passed: list[int] = []
        if self.collision is not None:
            return self.info(passed)
        lap_was_complete = self.race.lap_complete
        self.controller.set_command(cmd)
        c, quad, ctrl, race = self.client, self.quad, self.controller, self.race
        dx, dy, dz = self._drag
        get_pose, get_vel = pb.getBasePositionAndOrientation, pb.getBaseVelocity
        force, torque, step, contacts = (pb.applyExternalForce, pb.applyExternalTorque, pb.stepSimulation,
                                         pb.getContactPoints)
        world_frame = pb.WORLD_FRAME
        pos, orn = get_pose(quad, physicsClientId=c)
        for _ in range(n_steps):
            lin, ang = get_vel(quad, physicsClientId=c)
            qx, qy, qz, qw = orn
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_wxyz_to_rot_list(qw, qx, qy, qz)
            wb = (r00 * ang[0] + r10 * ang[1] + r20 * ang[2],
                  r01 * ang[0] + r11 * ang[1] + r21 * ang[2],
                  r02 * ang[0] + r12 * ang[1] + r22 * ang[2])
            thrust, tx, ty, tz = ctrl.step(wb)
            fx, fy, fz = 0.0, 0.0, thrust
            if dx or dy or dz:  # linear drag on the body-frame velocity
                fx -= dx * (r00 * lin[0] + r10 * lin[1] + r20 * lin[2])
                fy -= dy * (r01 * lin[0] + r11 * lin[1] + r21 * lin[2])
                fz -= dz * (r02 * lin[0] + r12 * lin[1] + r22 * lin[2])
            force(quad, -1, (r00 * fx + r01 * fy + r02 * fz, r10 * fx + r11 * fy + r12 * fz,
                             r20 * fx + r21 * fy + r22 * fz), pos, world_frame, physicsClientId=c)
            torque(quad, -1, (r00 * tx + r01 * ty + r02 * tz, r10 * tx + r11 * ty + r12 * tz,
                              r20 * tx + r21 * ty + r22 * tz), world_frame, physicsClientId=c)
            step(physicsClientId=c)
            t0 = self.t
            self.t = t0 + self.dt
            new_pos, orn = get_pose(quad, physicsClientId=c)
            gate = race.update(pos, new_pos, t0, self.t)
            pos = new_pos
            if gate is not None:
                passed.append(gate)
            hits = contacts(bodyA=quad, physicsClientId=c)
            if hits:
                self.collision = self._kind.get(hits[0][2], "obstacle")
                break
            if race.out_of_arena(pos):
                self.collision = "arena"
                break
            if race.lap_complete and not lap_was_complete:
                break
        return self.info(passed)

    def teleport(self, state: QuadState, t: float) -> StepInfo:
        """Place the drone at ``state`` at time ``t`` without physics (kinematic replay).

        Gate crossings along the straight segment from the previous position count as
        in flight; collisions are not checked (a replayed pose is taken as given). A state or
        time that is not finite is a ValueError, as in :meth:`reset`.
        """
        t = _checked_time(t)
        state = checked_state(state)
        pos, _ = pb.getBasePositionAndOrientation(self.quad, physicsClientId=self.client)
        r = quat_to_rot(state.q)
        pb.resetBasePositionAndOrientation(self.quad, state.p.tolist(), quat_to_pybullet(state.q),
                                           physicsClientId=self.client)
        pb.resetBaseVelocity(self.quad, state.v.tolist(), (r @ state.omega).tolist(), physicsClientId=self.client)
        gate = self.race.update(pos, state.p.tolist(), self.t, t)
        self.t = t
        return self.info([] if gate is None else [gate])

    def info(self, passed: list[int] | None = None) -> StepInfo:
        """Events so far; ``passed`` lists gates passed by the current call."""
        return StepInfo(t=self.t, next_gate=self.race.next_gate, new_gates=list(passed or []),
                        gate_times=list(self.race.gate_times), collision=self.collision,
                        lap_complete=self.race.lap_complete, lap_time=self.race.lap_time)

    # --- camera ----------------------------------------------------------------------------
    def require_camera(self) -> Camera:
        """The FPV camera; RuntimeError when this World was made without one."""
        if self.camera is None:
            raise RuntimeError("this World was made with camera=None; pass a CameraConfig to render")
        return self.camera

    def render(self, state: QuadState | None = None) -> np.ndarray:
        """FPV image (H, W, 3) uint8 at ``state``'s pose (default: the drone's current pose), the
        drone's own body where ``state`` puts it (see :meth:`render_pose`).
        """
        if state is None:
            s = self.state()
            return self.require_camera().render(s.p, s.q)
        return self.render_pose(state.p, state.q)

    def render_pose(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """FPV image (H, W, 3) uint8 seen from body pose (p world m, q wxyz), the drone's body moved
        there for the frame, as it is in a flight (behind its camera), then put back.

        A pose rendered while the body sits elsewhere (at the start, where :meth:`reset` leaves
        it) would show the drone there: a phantom that no flight sees. At the body's own pose
        nothing moves. Elsewhere its position and velocity come back exactly (PyBullet's reset of
        a pose zeroes the velocity, so it is set again) and its orientation within float rounding
        (PyBullet normalises the quaternion it is given): render other poses between flights, not
        in the middle of one.
        """
        c, body = self.client, self.quad
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=c)
        at = np.asarray(p, dtype=float).tolist(), quat_to_pybullet(q)
        if np.allclose(pos, at[0], rtol=0, atol=1e-12) and np.allclose(orn, at[1], rtol=0, atol=1e-12):
            return self.require_camera().render(p, q)
        lin, ang = pb.getBaseVelocity(body, physicsClientId=c)
        pb.resetBasePositionAndOrientation(body, *at, physicsClientId=c)
        try:
            return self.require_camera().render(p, q)
        finally:
            pb.resetBasePositionAndOrientation(body, pos, orn, physicsClientId=c)
            pb.resetBaseVelocity(body, lin, ang, physicsClientId=c)

    def close(self) -> None:
        """Disconnect the world's PyBullet client (idempotent)."""
        if self._own_client and pb.isConnected(self.client):
            pb.disconnect(self.client)

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

