"""fly --policy package.module:factory: a researcher's own controller under the study's protocol,
and one line naming it when it cannot be loaded or misbehaves."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bulletrace.flights.user_policy import PolicyError, load_policy, policy_ref, source_sha256
from bulletrace.types import Observation

ROOT = Path(__file__).resolve().parent.parent
TESTS = Path(__file__).resolve().parent


def _obs() -> Observation:
    return Observation(t=1.25, state=np.zeros(13))


@pytest.mark.unit
@pytest.mark.parametrize("factory, match", [
    ("helpers:nan_factory", r"act\(\) at t = 1.25 s returned .*nan.*expected 4 finite"),
    ("helpers:short_factory", r"returned \[9.81, 0.0, 0.0\]: expected 4 finite"),
    ("helpers:raising_factory", r"act\(\) at t = 1.25 s raised RuntimeError: my controller broke"),
])
def test_a_misbehaving_policy_is_named(factory, match):
    policy = load_policy(policy_ref(factory))
    with pytest.raises(PolicyError, match=match) as err:
        policy.act(_obs())
    assert str(err.value).startswith(f"policy {factory}: ")


@pytest.mark.unit
@pytest.mark.parametrize("text, match", [
    ("helpers", "expected package.module:factory"),
    ("no_such_module_xyz:f", "importing no_such_module_xyz raised ModuleNotFoundError"),
    ("helpers:missing", "helpers has no function missing"),
    ("helpers:no_act_factory", "returned object, which lacks rate_hz, reset, act"),
    ("helpers:boom_factory", r"boom_factory\(\) raised KeyError: 'weights.zip'"),
])
def test_a_policy_that_cannot_be_loaded_is_one_line(text, match):
    with pytest.raises(PolicyError, match=match):
        load_policy(policy_ref(text))


@pytest.mark.unit
def test_a_good_policy_passes_its_commands_and_its_source_is_hashed():
    policy = load_policy(policy_ref("helpers:hover_factory"))
    assert policy.rate_hz == 50.0 and policy.front_end is None
    from bulletrace.geometry import GRAVITY

    np.testing.assert_allclose(policy.act(_obs()), [GRAVITY, 0, 0, 0], atol=1e-9)
    assert len(source_sha256(policy_ref("helpers:hover_factory"))) == 64


@pytest.mark.integration
def test_fly_evaluates_a_user_policy_by_the_protocol(tmp_path):
    """The example reference tracker flies a lap through bulletrace fly --policy (results.json, the
    table; the network's part of the flight is the policy's); a broken policy stops the job with
    one line naming it."""
    out = tmp_path / "fly"
    res = subprocess.run([sys.executable, "-m", "bulletrace", "fly", "--policy",
                          "examples.reference_tracker:factory", "--laps", "test_03", "--no-video", "--out", str(out)],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-2000:]
    results = json.loads((out / "results.json").read_text())
    row = results["flights"][0]
    assert row["gates"] >= 1 and row["network_share"] > 0.9 and "success" in res.stdout
    assert results["summary"]["checkpoint"] == "policy:examples.reference_tracker:factory"
    bad = subprocess.run([sys.executable, "-m", "bulletrace", "fly", "--policy", "helpers:nan_factory",
                          "--laps", "test_00", "--no-video", "--out", str(tmp_path / "bad")],
                         capture_output=True, text=True, cwd=TESTS)
    assert bad.returncode == 2
    last = bad.stderr.strip().splitlines()[-1]
    assert last.startswith("bulletrace fly: error: policy helpers:nan_factory: act() at t")


def test_the_ppo_example_trains_and_flies_under_the_protocol(tmp_path):
    """examples/ppo_race.py writes the policy and its normalisation; examples/ppo_policy.py flies it
    through fly --policy (the network's part of the flight is PPO's); its observation is the env's
    at the same state (the one race_observation)."""
    pytest.importorskip("stable_baselines3", reason="the rl extra (part of .[dev])")
    import os

    ppo = tmp_path / "ppo"
    res = subprocess.run([sys.executable, str(ROOT / "examples" / "ppo_race.py"), "--steps", "512", "--envs", "1",
                          "--out", str(ppo)], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-2000:]
    assert (ppo / "ppo_race.zip").exists() and (ppo / "vecnormalize.pkl").exists()
    curve = json.loads((ppo / "curve.json").read_text())
    assert all(r["steps"] <= 512 for r in curve), "no bin labelled past the steps run"
    log = (ppo / "sb3_log" / "progress.csv").read_text().splitlines()  # SB3's log in the run's folder, not /tmp
    assert "time/total_timesteps" in log[0].split(",") and len(log) >= 2
    out = tmp_path / "fly"
    fly = subprocess.run([sys.executable, "-m", "bulletrace", "fly", "--policy", "examples.ppo_policy:policy",
                          "--laps", "test_00", "--no-video", "--out", str(out)],
                         capture_output=True, text=True, cwd=ROOT, env={**os.environ, "PPO_DIR": str(ppo)})
    assert fly.returncode == 0, fly.stderr[-2000:]
    row = json.loads((out / "results.json").read_text())["flights"][0]
    assert row["network_share"] > 0.9

    sys.path.insert(0, str(ROOT))
    try:
        from examples.ppo_policy import PPOPolicy
    finally:
        sys.path.remove(str(ROOT))
    from bulletrace.flights.envs import RaceEnv

    env = RaceEnv("flat", lap="train_00")
    o_env, _ = env.reset(seed=3)
    pol = PPOPolicy(ppo)
    pol.use_track(env.track)
    pol.reset()
    for _ in range(30):  # a few steps in: time since the start, the gate in the body frame
        o_env, *_ = env.step(np.array([10.5, 0.2, 0.0, 0.1]))
    mine = pol.observation(Observation(t=env.world.t - 0.3, state=o_env["state"], next_gate=env.world.race.next_gate))
    again = pol.observation(Observation(t=env.world.t, state=o_env["state"], next_gate=env.world.race.next_gate))
    for k in ("state", "gate"):
        np.testing.assert_allclose(again[k], o_env[k], atol=1e-12)
    assert again["progress"][0] == o_env["progress"][0]
    np.testing.assert_allclose(again["progress"][1] - mine["progress"][1], 0.3, atol=1e-9)
    a = pol.act(Observation(t=env.world.t, state=o_env["state"], next_gate=0))
    high = env.action_space.high
    assert a.shape == (4,) and 0 <= a[0] <= high[0] and np.all(np.abs(a[1:]) <= high[1])
    env.close()
