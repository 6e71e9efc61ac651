"""Gymnasium environment over :class:`bulletrace.sim.world.World`.

``gymnasium.make("bulletrace/Race-v0", track="flat")`` — an episode is one lap of the track,
from its start state (or, with ``lap=``, from a reference lap's flying start). The
registration sets ``max_episode_steps=2000`` (20 s at the default 100 Hz): gymnasium's
``TimeLimit`` truncates; pass ``max_episode_steps=`` to ``gymnasium.make`` to change it.

- **action** (4,) float32: (c, ωx, ωy, ωz) — collective thrust per unit mass (m/s²) and
  body rates (rad/s), held for one control period (``control_hz``, default 100 Hz). The Box
  is the drone's range: c in [0, max_thrust / mass] (21.7 m/s² for the default 1 kg drone),
  rates in ±max_rate (6 rad/s). A finite action outside it is clipped to it (what
  gymnasium's ``ClipAction`` does; the drone saturates there anyway); an action that is not
  4 finite numbers (NaN, inf, a wrong shape) is a ValueError naming the entry, e.g.
  ``action[1]: expected a finite number ...``. Hover is (9.81, 0, 0, 0).
- **observation**, a Dict:

  ``state`` (13,)     p (world m), q (w, x, y, z body→world), v (world m/s), ω (body rad/s)
  ``gate`` (7,)       the next gate in the body frame (x forward, y left, z up): its centre
                      (3, m), its flight direction (3, unit) and its opening (1, m); after
                      the last gate, the last one
  ``progress`` (2,)   gates passed / all gates, and time since reset (s)
  ``reference`` (13,) the reference lap's state (as ``state``) at this time — only with ``lap=``
  ``image`` (H, W, 3) uint8 FPV frame at every step — only with ``camera=``

- **reward** per step: the decrease of the distance to the next gate's centre (m; flying
  towards it at 10 m/s for 0.01 s earns 0.1), +``gate_bonus`` (default 10) per gate passed,
  −``crash_penalty`` (default 10) on a collision. A lap flown straight through the gates
  earns about its path length plus 10 per gate.
- **terminated**: a collision (gate, floor, obstacle, arena bounds) or the lap complete;
  **truncated**: the registration's step limit (or ``max_seconds`` when given).
- ``reset(seed=s)``: the start state perturbed by uniform noise of ``start_noise_pos`` m and
  ``start_noise_vel`` m/s from the env's generator seeded by ``s``: the same seed gives the
  same episode. ``options={"state": x}`` starts at the 13-value state x.
- ``render()`` (``render_mode="rgb_array"``): the FPV frame at the drone's pose, whether
  or not the observation has images (a camera is made for it on first use).
- **info**: the step's events (:meth:`bulletrace.sim.race.StepInfo.as_dict`).
"""

from __future__ import annotations

from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from bulletrace.geometry import quat_from_yaw, quat_to_rot
from bulletrace.sim.camera import Camera, CameraConfig
from bulletrace.sim.quadrotor import QuadrotorConfig
from bulletrace.sim.track import Track, load_track
from bulletrace.sim.world import QuadState, World, WorldConfig, checked_state
from bulletrace.trajectory import lap_dir, load_lap, reference_state
from bulletrace.types import checked_command

ENV_ID = "bulletrace/Race-v0"
MAX_EPISODE_STEPS = 2000  # 20 s at the default control rate
ACTION_DESCRIPTION = ("(c m/s², ωx, ωy, ωz rad/s): collective thrust per unit mass and body rates; finite "
                      "actions outside the Box are clipped to it, NaN or inf is a ValueError")


def _number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def race_observation(track: Track, state: np.ndarray, next_gate: int, elapsed: float) -> dict[str, np.ndarray]:
    """The env's ``state``, ``gate`` and ``progress`` entries for a state (13,) whose race's next gate
    is ``next_gate`` (the last gate once all are passed), ``elapsed`` s after the episode's start: what a
    policy trained on :class:`RaceEnv` needs (e.g. ``examples/ppo_policy.py`` flying under the protocol).
    """
    state = np.asarray(state, dtype=float)
    g = min(int(next_gate), track.n_gates - 1)
    r_bw = quat_to_rot(state[3:7]).T  # world -> body
    gate = np.concatenate([r_bw @ (track.positions[g] - state[:3]), r_bw @ track.normals[g], [track.sizes[g]]])
    return {"state": state, "gate": gate, "progress": np.array([int(next_gate) / track.n_gates, float(elapsed)])}


class RaceEnv(gym.Env):
    """One quadrotor racing a track; see the module docstring for spaces, reward and limits.

    Args:
        track: a track name under ``worlds/`` or a :class:`Track`.
        camera: False, True (the default FPV camera) or a :class:`CameraConfig`: ``image`` in
            the observation.
        lap: a reference lap of the track (e.g. ``"train_00"``): start at its flying start and
            observe its ``reference`` state.
        control_hz, physics_hz: action rate and simulation rate (a multiple of it), Hz.
        max_seconds: None (the registration's step limit truncates), or a simulated-time limit.
        gate_bonus, crash_penalty: reward terms (see the module doc).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 15}

    def __init__(self, track: str | Track = "flat", camera: bool | CameraConfig = False, lap: str | None = None,
                 control_hz: float = 100.0, physics_hz: float = 500.0, max_seconds: float | None = None,
                 start_noise_pos: float = 0.2, start_noise_vel: float = 0.5, gate_bonus: float = 10.0,
                 crash_penalty: float = 10.0, quadrotor: QuadrotorConfig | None = None,
                 render_mode: str | None = None):
        cam = camera if isinstance(camera, CameraConfig) else (CameraConfig() if camera else None)
        wcfg = WorldConfig(physics_hz=physics_hz, quadrotor=quadrotor or QuadrotorConfig(), camera=cam)
        wcfg.validate("<RaceEnv>", "")  # physics_hz first: control_hz is checked against it
        for name, value, ok, expected in (
                ("control_hz", control_hz, _number(control_hz) and 0 < control_hz <= physics_hz,
                 f"a rate in (0, physics_hz = {physics_hz}] Hz"),
                ("max_seconds", max_seconds, max_seconds is None or (_number(max_seconds) and max_seconds > 0),
                 "None or a time limit > 0 s"),
                ("start_noise_pos", start_noise_pos, _number(start_noise_pos) and 0 <= start_noise_pos < np.inf,
                 "a finite noise amplitude >= 0 m"),
                ("start_noise_vel", start_noise_vel, _number(start_noise_vel) and 0 <= start_noise_vel < np.inf,
                 "a finite noise amplitude >= 0 m/s"),
                ("gate_bonus", gate_bonus, _number(gate_bonus) and np.isfinite(gate_bonus), "a finite number"),
                ("crash_penalty", crash_penalty, _number(crash_penalty) and np.isfinite(crash_penalty),
                 "a finite number"),
                ("render_mode", render_mode, render_mode in (None, "rgb_array"), "None or 'rgb_array'")):
            if not ok:
                raise ValueError(f"{name}: expected {expected}, got {value!r}")
        self.track = track if isinstance(track, Track) else load_track(track)
        self.reference = None
        if lap is not None:
            path = lap_dir(self.track.source) / f"{lap}.csv"  # laps live under the track file's stem
            if not path.exists():
                raise ValueError(f"lap: expected a lap of track '{self.track.name}' (a file {path}), got {lap!r}")
            self.reference = load_lap(path, self.track)
        self.world = World(self.track, wcfg)
        steps = physics_hz / control_hz
        if abs(steps - round(steps)) > 1e-9:
            raise ValueError(f"physics_hz ({physics_hz}) must be a multiple of control_hz ({control_hz})")
        self.n_sub = int(round(steps))
        self.max_seconds = max_seconds
        self.start_noise_pos, self.start_noise_vel = start_noise_pos, start_noise_vel
        self.gate_bonus, self.crash_penalty = float(gate_bonus), float(crash_penalty)
        self.render_mode = render_mode
        self._render_camera: Any = None  # a Camera of its own for render() when the world has none
        qc = self.world.cfg.quadrotor
        self.action_space = spaces.Box(
            low=np.array([0.0, -qc.max_rate, -qc.max_rate, -qc.max_rate], dtype=np.float32),
            high=np.array([qc.max_collective, qc.max_rate, qc.max_rate, qc.max_rate], dtype=np.float32))
        cast(Any, self.action_space).description = ACTION_DESCRIPTION  # ours, for people and tools
        self._action_low = self.action_space.low.astype(float)
        self._action_high = self.action_space.high.astype(float)
        obs: dict[str, spaces.Space] = {"state": spaces.Box(-np.inf, np.inf, shape=(13,), dtype=np.float64),
               "gate": spaces.Box(-np.inf, np.inf, shape=(7,), dtype=np.float64),
               "progress": spaces.Box(0.0, np.inf, shape=(2,), dtype=np.float64)}
        if self.reference is not None:
            obs["reference"] = spaces.Box(-np.inf, np.inf, shape=(13,), dtype=np.float64)
        if cam is not None:
            obs["image"] = spaces.Box(0, 255, shape=(cam.height, cam.width, 3), dtype=np.uint8)
        self.observation_space = spaces.Dict(obs)
        self._t0 = 0.0
        self._dist = 0.0

    # --- observation and reward ------------------------------------------------------------
    def _gate_index(self) -> int:
        return min(self.world.race.next_gate, self.track.n_gates - 1)

    def _gate_distance(self, s: QuadState) -> float:
        return float(np.linalg.norm(self.track.positions[self._gate_index()] - s.p))

    def _obs(self) -> dict[str, np.ndarray]:
        s = self.world.state()
        out = race_observation(self.track, s.as_array(), self.world.race.next_gate, self.world.t - self._t0)
        if self.reference is not None:
            out["reference"] = reference_state(self.reference, self.world.t)
        if self.world.camera is not None:
            out["image"] = self.world.require_camera().render(s.p, s.q)
        return out

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode (perturbed start from the env's generator, or ``options['state']``): (obs, info)."""
        super().reset(seed=seed)
        tr, t0 = self.track, 0.0
        if options and "state" in options:
            state = checked_state(QuadState.from_array(options["state"], "options['state']"), "options['state']")
        else:
            dp = self.np_random.uniform(-self.start_noise_pos, self.start_noise_pos, 3)
            dv = self.np_random.uniform(-self.start_noise_vel, self.start_noise_vel, 3)
            if self.reference is not None:
                t0 = float(self.reference.t0)
                x = QuadState.from_array(reference_state(self.reference, t0))
                state = QuadState(x.p + dp, x.q, x.v + dv, x.omega)
            else:
                state = QuadState(tr.start_position + dp, quat_from_yaw(tr.start_yaw), tr.start_velocity + dv,
                                  np.zeros(3))
        self.world.reset(state, t=t0)
        self._t0 = t0
        self._dist = self._gate_distance(self.world.state())
        return self._obs(), self.world.info().as_dict()

    def step(self, action):
        """One control period; ``action`` is clipped to the Box, a non-finite one is a ValueError."""
        a = checked_command(action, "action", " (finite actions outside the Box are clipped to it; NaN and inf "
                                              "are refused)")
        a = np.clip(a, self._action_low, self._action_high)
        gate_before = self._gate_index()
        info = self.world.step(a, self.n_sub)
        s = self.world.state()
        # Progress towards the gate that was next before the step (its centre, then the new next gate).
        d_old = float(np.linalg.norm(self.track.positions[gate_before] - s.p))
        reward = self._dist - d_old + self.gate_bonus * len(info.new_gates)
        self._dist = self._gate_distance(s)
        if info.collision:
            reward -= self.crash_penalty
        terminated = info.done
        truncated = (not terminated and self.max_seconds is not None
                     and self.world.t - self._t0 >= self.max_seconds - 1e-9)
        return self._obs(), float(reward), terminated, truncated, info.as_dict()

    def render(self) -> np.ndarray | None:
        """The FPV frame (H, W, 3) uint8 at the drone's pose in ``rgb_array`` mode (None otherwise)."""
        if self.render_mode != "rgb_array":
            return None
        if self.world.camera is not None:
            return self.world.render()
        if self._render_camera is None:
            self._render_camera = Camera(self.world.client, CameraConfig())
        s = self.world.state()
        return self._render_camera.render(s.p, s.q)

    def close(self):
        """Disconnect the env's PyBullet client(s)."""
        self.world.close()


def register() -> None:
    """Register :data:`ENV_ID` with gymnasium (done on import of this module)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="bulletrace.flights.envs:RaceEnv", max_episode_steps=MAX_EPISODE_STEPS)


register()
