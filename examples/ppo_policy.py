"""The PPO policy of ``examples/ppo_race.py`` as a bulletrace Policy, flown under the study's protocol.

    python examples/ppo_race.py --steps 100000 --out runs/ppo
    PPO_DIR=runs/ppo bulletrace fly --policy examples.ppo_policy:policy --laps test --reps 3

``policy()`` reads ``ppo_race.zip`` and ``vecnormalize.pkl`` from ``$PPO_DIR`` (default
``runs/ppo``) and builds, each tick, the observation the policy was trained on from what the
rollout gives (:class:`bulletrace.types.Observation`): ``state`` (13), ``gate`` (the next gate's
centre and normal in the body frame, its size; 7) and ``progress`` (gates passed / all, seconds since
the flight's first tick). Its action in [-1, 1]⁴ is rescaled to the env's Box (c m/s², body rates
rad/s), as ``gym.wrappers.RescaleAction`` did in training. The PPO policy was trained on 6 s
episodes from the track's start; the protocol starts it on a lap's flying start, 3 m before gate 0.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from bulletrace.flights.envs import race_observation
from bulletrace.sim.quadrotor import QuadrotorConfig


class PPOPolicy:
    """A Stable-Baselines3 PPO model with its VecNormalize statistics, at the env's 100 Hz."""

    rate_hz = 100.0

    def __init__(self, folder: str | Path):
        try:
            from stable_baselines3 import PPO
        except ImportError:
            raise ValueError("examples.ppo_policy: needs stable-baselines3: pip install -e '.[rl]'") from None
        import pickle

        folder = Path(folder)
        model, stats = folder / "ppo_race.zip", folder / "vecnormalize.pkl"
        for f in (model, stats):
            if not f.exists():
                raise ValueError(f"examples.ppo_policy: {f} not found (train with: python examples/ppo_race.py "
                                 f"--out {folder}; PPO_DIR names the folder)")
        self.model = PPO.load(str(model), device="cpu")
        with open(stats, "rb") as fh:
            self.norm = pickle.load(fh)  # a VecNormalize without its envs: normalize_obs() is what we need
        qc = QuadrotorConfig()
        self.low = np.array([0.0, -qc.max_rate, -qc.max_rate, -qc.max_rate])
        self.high = np.array([qc.max_collective, qc.max_rate, qc.max_rate, qc.max_rate])
        self.track: Any = None
        self.t_first: float | None = None

    def use_track(self, track: Any) -> None:
        self.track = track

    def reset(self) -> None:
        self.t_first = None

    def observation(self, obs: Any) -> dict[str, np.ndarray]:
        """The env's Dict observation (:func:`bulletrace.flights.envs.race_observation`) from a rollout tick."""
        if self.track is None:
            raise ValueError("examples.ppo_policy: the rollout did not give the track (use_track)")
        if self.t_first is None:
            self.t_first = float(obs.t)
        return race_observation(self.track, obs.state, int(obs.next_gate or 0), float(obs.t) - self.t_first)

    def act(self, obs: Any) -> np.ndarray:
        o = self.norm.normalize_obs({k: v[None] for k, v in self.observation(obs).items()})
        a, _ = self.model.predict(o, deterministic=True)
        a = np.clip(np.asarray(a, dtype=float).reshape(4), -1.0, 1.0)
        return self.low + (a + 1.0) * 0.5 * (self.high - self.low)


def policy() -> PPOPolicy:
    """The factory ``fly --policy examples.ppo_policy:policy`` calls: the PPO run in ``$PPO_DIR``."""
    return PPOPolicy(os.environ.get("PPO_DIR", "runs/ppo"))
