"""The gymnasium environment: registered id, spaces, determinism of seeded episodes."""

import gymnasium as gym
import numpy as np

import bulletrace.envs  # noqa: F401  (registers the id)
from bulletrace.envs import ENV_ID


def run_episode(env, seed: int, steps: int = 30):
    obs, info = env.reset(seed=seed)
    states = [obs["state"]]
    for k in range(steps):
        obs, reward, terminated, truncated, info = env.step(np.array([9.81, 0.2 * np.sin(k / 5), 0.0, 0.1]))
        states.append(obs["state"])
        if terminated or truncated:
            break
    return np.array(states), obs


def test_registered_and_spaces():
    env = gym.make(ENV_ID, track="flat", camera=True)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["image"].shape == (300, 400, 3)
    assert info["next_gate"] == 0
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert isinstance(reward, float) and "collision" in info
    env.close()


def test_same_seed_same_episode_and_seeds_randomise():
    env = gym.make(ENV_ID, track="flat", camera=False)
    a, _ = run_episode(env, 3)
    b, _ = run_episode(env, 3)
    c, _ = run_episode(env, 4)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a[0, :3] - c[0, :3]).max() > 1e-3  # the seed moves the start
    env.close()


def test_truncates_at_time_limit():
    env = gym.make(ENV_ID, track="flat", camera=False, max_seconds=0.5, start_noise_pos=0.0, start_noise_vel=0.0)
    env.reset(seed=0)
    done = False
    n = 0
    while not done:
        _, _, terminated, truncated, _ = env.step(np.array([9.81, 0, 0, 0]))
        done = terminated or truncated
        n += 1
    assert truncated and not terminated and n == 50
    env.close()
