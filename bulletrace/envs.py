"""Gymnasium environment over :class:`bulletrace.world.World`.

``gymnasium.make("bulletrace/Race-v0", track="flat", camera=True)``

- action: (c, ωx, ωy, ωz) — mass-normalised collective thrust (m/s²) and body rates
  (rad/s), held for one control period (``control_hz``, default 100 Hz). The Box is the
  drone's range: c in [0, max_thrust / mass], rates in ±max_rate. A finite action outside
  it is clipped to it (what gymnasium's ``ClipAction`` wrapper does; the controller
  saturates rates and rotor thrusts at these limits anyway); an action that is not 4
  finite numbers (NaN, inf, a wrong shape) is a ValueError naming the entry, e.g.
  ``action[1]: expected a finite number ...``. ``action_space.description`` says so too.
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
from bulletrace.world import QuadState, World, WorldConfig, checked_state

ENV_ID = "bulletrace/Race-v0"
ACTION_DESCRIPTION = ("(c m/s², ωx, ωy, ωz rad/s): collective thrust per unit mass and body rates; finite "
                      "actions outside the Box are clipped to it, NaN or inf is a ValueError")


class RaceEnv(gym.Env):
    """One quadrotor racing a track; see the module docstring for the spaces."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 15}

    def __init__(self, track: str | Track = "flat", camera: bool | CameraConfig = False,
                 control_hz: float = 100.0, physics_hz: float = 500.0, max_seconds: float = 20.0,
                 start_noise_pos: float = 0.2, start_noise_vel: float = 0.5,
                 quadrotor: QuadrotorConfig | None = None, render_mode: str | None = None):
        cam = camera if isinstance(camera, CameraConfig) else (CameraConfig() if camera else None)
        wcfg = WorldConfig(physics_hz=physics_hz, quadrotor=quadrotor or QuadrotorConfig(), camera=cam)
        wcfg.validate("<RaceEnv>", "")  # physics_hz first: control_hz is checked against it

        def number(v) -> bool:
            return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)

        for name, value, ok, expected in (
                ("control_hz", control_hz, number(control_hz) and 0 < control_hz <= physics_hz,
                 f"a rate in (0, physics_hz = {physics_hz}] Hz"),
                ("max_seconds", max_seconds, number(max_seconds) and max_seconds > 0, "a time limit > 0 s"),
                ("start_noise_pos", start_noise_pos, number(start_noise_pos) and 0 <= start_noise_pos < np.inf,
                 "a finite noise amplitude >= 0 m"),
                ("start_noise_vel", start_noise_vel, number(start_noise_vel) and 0 <= start_noise_vel < np.inf,
                 "a finite noise amplitude >= 0 m/s")):
            if not ok:
                raise ValueError(f"{name}: expected {expected}, got {value!r}")
        self.track = track if isinstance(track, Track) else load_track(track)
        self.world = World(self.track, wcfg)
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
        self.action_space.description = ACTION_DESCRIPTION  # not a gymnasium field: for people and tools
        self._action_low = self.action_space.low.astype(float)
        self._action_high = self.action_space.high.astype(float)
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
            state = checked_state(QuadState.from_array(options["state"], "options['state']"), "options['state']")
        else:
            dp = self.np_random.uniform(-self.start_noise_pos, self.start_noise_pos, 3)
            dv = self.np_random.uniform(-self.start_noise_vel, self.start_noise_vel, 3)
            state = QuadState(tr.start_position + dp, quat_from_yaw(tr.start_yaw), tr.start_velocity + dv,
                              np.zeros(3))
        self.world.reset(state)
        return self._obs(), self.world.info().as_dict()

    def step(self, action):
        """One control period; ``action`` is clipped to the Box, a non-finite one is a ValueError."""
        expected = "4 finite numbers (c m/s², ωx, ωy, ωz rad/s)"
        try:
            a = np.asarray(action, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"action: expected {expected}, got {action!r}") from None
        if a.shape != (4,):
            raise ValueError(f"action: expected {expected}, got shape {a.shape}")
        if not np.isfinite(a).all():
            i = int(np.flatnonzero(~np.isfinite(a))[0])
            raise ValueError(f"action[{i}]: expected a finite number (finite actions outside the Box are "
                             f"clipped to it; NaN and inf are refused), got {a[i]}")
        a = np.clip(a, self._action_low, self._action_high)
        info = self.world.step(a, self.n_sub)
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
