"""The gymnasium environment: registered id, spaces, determinism of seeded episodes."""

import gymnasium as gym
import numpy as np
import pytest

import bulletrace.flights.envs  # noqa: F401  (registers the id)
from bulletrace.flights.envs import ENV_ID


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


def test_registration_limit_render_and_check_env():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(ENV_ID, render_mode="rgb_array")
    assert env.spec.max_episode_steps == 2000
    check_env(env.unwrapped, skip_render_check=False)
    env.reset(seed=0)
    frame = env.render()  # no camera in the observation, yet a frame
    assert frame.shape == (300, 400, 3) and frame.dtype == np.uint8 and frame.std() > 5
    assert "image" not in env.observation_space.spaces
    env.close()


def test_gate_observation_and_progress_reward():
    """The drone 5 m in front of gate 0 on its axis, facing it: the gate is 5 m ahead (x forward) and
    points away; flying at it at 10 m/s for one step earns the distance covered."""
    import bulletrace.flights.envs as envs

    env = envs.RaceEnv("flat", start_noise_pos=0.0, start_noise_vel=0.0)
    tr = env.track
    yaw = tr.yaws[0]
    p = tr.positions[0] - 5.0 * tr.normals[0]
    q = np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
    x = np.concatenate([p, q, 10.0 * tr.normals[0], np.zeros(3)])
    obs, _ = env.reset(seed=0, options={"state": x})
    np.testing.assert_allclose(obs["gate"], [5.0, 0, 0, 1.0, 0, 0, 2.5], atol=1e-9)
    np.testing.assert_allclose(obs["progress"], [0.0, 0.0])
    obs, r, term, trunc, _ = env.step(np.array([9.81, 0, 0, 0]))
    # 0.01 s at 10 m/s along the axis: 0.1 m closer (within 1 mm: drag and gravity act too).
    assert abs(r - 0.1) < 1e-3 and abs(obs["gate"][0] - 4.9) < 1e-3
    assert obs["progress"][1] == pytest.approx(0.01)
    total = r
    for _ in range(100):
        obs, r, term, trunc, info = env.step(np.array([9.81, 0, 0, 0]))
        total += r
        if obs["progress"][0] > 0:
            break
    # Through gate 0: the bonus, and the observation now shows gate 1.
    assert obs["progress"][0] == pytest.approx(0.1) and total > 10.0
    rel = tr.positions[1] - env.world.state().p
    assert np.linalg.norm(obs["gate"][:3]) == pytest.approx(np.linalg.norm(rel), rel=1e-9)
    env.close()


def test_reference_lap_observation():
    from bulletrace.trajectory import reference_state

    env = gym.make(ENV_ID, lap="train_00", start_noise_pos=0.0, start_noise_vel=0.0)
    obs, _ = env.reset(seed=0)
    ref = env.unwrapped.reference
    np.testing.assert_allclose(obs["reference"], reference_state(ref, ref.t0), atol=1e-12)
    np.testing.assert_allclose(obs["state"][:3], obs["reference"][:3], atol=1e-12)
    obs, *_ = env.step(np.array([9.81, 0, 0, 0]))
    np.testing.assert_allclose(obs["reference"], reference_state(ref, ref.t0 + 0.01), atol=1e-9)
    with pytest.raises(ValueError, match="lap: expected a lap of track 'flat'"):
        gym.make(ENV_ID, lap="nope")
    env.close()
