"""Gymnasium environment over :class:`bulletrace.world.World`.

``gymnasium.make("bulletrace/Race-v0", track="flat", camera=True)``

- action: (c, ωx, ωy, ωz) — mass-normalised collective thrust (m/s²) and body rates
  (rad/s), held for one control period (``control_hz``, default 100 Hz).
- observation: a dict with ``state`` (13,) = p (world m), q (w, x, y, z), v (world m/s),
  ω (body rad/s), and, when the camera is on, ``image`` (H, W, 3) uint8 rendered at every
  control step.
- reward: +1 for each gate passed in order, −1 on a collision (a simple default; the
  imitation-learning pipeline does not use it).
- terminated: collision or lap complete; truncated: ``max_seconds`` of simulated time.
- ``reset(seed=s)``: the start state from the track file, perturbed by uniform noise of
  ``start_noise_pos`` m and ``start_noise_vel`` m/s drawn from the env's generator seeded
  by ``s`` — the same seed gives the same episode.
- info: the step's events (:meth:`bulletrace.race.StepInfo.as_dict`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from bulletrace.camera import CameraConfig
from bulletrace.geometry import quat_from_yaw
from bulletrace.quadrotor import QuadrotorConfig
from bulletrace.track import Track, load_track
from bulletrace.world import QuadState, World, WorldConfig

ENV_ID = "bulletrace/Race-v0"


class RaceEnv(gym.Env):
    """One quadrotor racing a track; see the module docstring for the spaces."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 15}

    def __init__(self, track: str | Track = "flat", camera: bool | CameraConfig = False,
                 control_hz: float = 100.0, physics_hz: float = 500.0, max_seconds: float = 20.0,
                 start_noise_pos: float = 0.2, start_noise_vel: float = 0.5,
                 quadrotor: QuadrotorConfig | None = None, render_mode: str | None = None):
        self.track = track if isinstance(track, Track) else load_track(track)
        cam = camera if isinstance(camera, CameraConfig) else (CameraConfig() if camera else None)
        self.world = World(self.track, WorldConfig(physics_hz=physics_hz, quadrotor=quadrotor or QuadrotorConfig(),
                                                   camera=cam))
        steps = physics_hz / control_hz
        if abs(steps - round(steps)) > 1e-9:
            raise ValueError(f"physics_hz ({physics_hz}) must be a multiple of control_hz ({control_hz})")
        self.n_sub = int(round(steps))
        self.max_seconds = max_seconds
        self.start_noise_pos, self.start_noise_vel = start_noise_pos, start_noise_vel
        self.render_mode = render_mode
        qc = self.world.cfg.quadrotor
        self.action_space = spaces.Box(
            low=np.array([0.0, -qc.max_rate, -qc.max_rate, -qc.max_rate], dtype=np.float32),
            high=np.array([qc.max_collective, qc.max_rate, qc.max_rate, qc.max_rate], dtype=np.float32))
        obs = {"state": spaces.Box(-np.inf, np.inf, shape=(13,), dtype=np.float64)}
        if cam is not None:
            obs["image"] = spaces.Box(0, 255, shape=(cam.height, cam.width, 3), dtype=np.uint8)
        self.observation_space = spaces.Dict(obs)

    def _obs(self) -> dict[str, np.ndarray]:
        s = self.world.state()
        out = {"state": s.as_array()}
        if self.world.camera is not None:
            out["image"] = self.world.camera.render(s.p, s.q)
        return out

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        tr = self.track
        if options and "state" in options:
            state = QuadState.from_array(options["state"])
        else:
            dp = self.np_random.uniform(-self.start_noise_pos, self.start_noise_pos, 3)
            dv = self.np_random.uniform(-self.start_noise_vel, self.start_noise_vel, 3)
            state = QuadState(tr.start_position + dp, quat_from_yaw(tr.start_yaw), tr.start_velocity + dv,
                              np.zeros(3))
        self.world.reset(state)
        return self._obs(), self.world.info().as_dict()

    def step(self, action):
        info = self.world.step(np.asarray(action, dtype=float), self.n_sub)
        reward = float(len(info.gates_passed)) - (1.0 if info.collision else 0.0)
        terminated = info.done
        truncated = (not terminated) and self.world.t >= self.max_seconds - 1e-9
        return self._obs(), reward, terminated, truncated, info.as_dict()

    def render(self):
        if self.world.camera is None:
            return None
        return self.world.render()

    def close(self):
        self.world.close()


def register() -> None:
    """Register :data:`ENV_ID` with gymnasium (done on import of this module)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="bulletrace.envs:RaceEnv")


register()
