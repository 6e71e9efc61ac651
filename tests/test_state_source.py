"""Flights on the drone's own state estimate (``state_source: estimate``): the policy sees the
EKF's estimate, the episode keeps the true state beside it, the expert still flies the lap,
ground-truth flights are as before, and bad settings are refused by name."""

import numpy as np
import pytest

from bulletrace.config import ConfigError
from bulletrace.control.mpc import MPCConfig, MPCExpert
from bulletrace.dataset import read_episode, write_episode
from bulletrace.evaluation.protocol import EvalConfig
from bulletrace.flights.collect import CollectConfig
from bulletrace.flights.rollout import RolloutConfig, rollout
from bulletrace.geometry import attitude_error_deg
from bulletrace.sim.world import World, WorldConfig
from bulletrace.trajectory import lap_dir, load_lap


class Seeing:
    """The MPC expert, recording the state each observation carried."""

    def __init__(self, expert):
        self.expert, self.rate_hz, self.seen = expert, expert.rate_hz, []

    def reset(self):
        self.expert.reset()
        self.seen = []

    def act(self, obs):
        self.seen.append((obs.t, np.array(obs.state)))
        return self.expert.act(obs)


@pytest.fixture(scope="module")
def flights():
    with World("flat", WorldConfig(camera=None)) as world:
        ref = load_lap(lap_dir("flat") / "test_02.csv", world.track)
        out = {}
        for src in ("ground_truth", "estimate"):
            pilot = Seeing(MPCExpert(MPCConfig()))
            rc = RolloutConfig(record_hz=pilot.rate_hz, camera_hz=None, state_source=src)
            ep = rollout(world, pilot, ref, expert=pilot.expert, config=rc, rng=np.random.default_rng(7))
            out[src] = (ep, pilot.seen)
    return out


def test_the_expert_flies_the_lap_on_its_estimate(flights):
    ep, _ = flights["estimate"]
    assert ep.success and ep.gates_passed == 10
    err = np.linalg.norm(ep.state[:, :3] - ep.reference[:, :3], axis=1)
    assert np.mean(err) < 0.15  # the expert on ground truth: ~0.02 m; the estimate costs a few cm
    pos = np.linalg.norm(ep.estimate[:, :3] - ep.state[:, :3], axis=1)
    att = attitude_error_deg(ep.estimate[:, 3:7], ep.state[:, 3:7])
    assert np.sqrt(np.mean(pos ** 2)) < 0.1 and np.sqrt(np.mean(att ** 2)) < 2.0  # the targets
    assert np.sqrt(np.mean(pos ** 2)) > 1e-3  # and it is an estimate, not the truth passed through


def test_the_policy_sees_the_estimate_and_the_episode_keeps_both(flights):
    ep, seen = flights["estimate"]
    assert ep.estimate.shape == ep.state.shape and ep.meta["state_source"] == "estimate"
    rows = {round(t, 6): i for i, t in enumerate(ep.t)}
    matched = 0
    for t, s in seen:
        i = rows.get(round(t, 6))
        if i is not None:
            np.testing.assert_array_equal(s, ep.estimate[i])  # what the policy saw is what was recorded
            assert not np.array_equal(s, ep.state[i])
            matched += 1
    assert matched > 0.9 * len(seen)


def test_ground_truth_flights_see_the_truth(flights):
    ep, seen = flights["ground_truth"]
    assert ep.estimate is None and ep.meta["state_source"] == "ground_truth"
    rows = {round(t, 6): i for i, t in enumerate(ep.t)}
    for t, s in seen[:50]:
        np.testing.assert_array_equal(s, ep.state[rows[round(t, 6)]])


def test_estimate_round_trips_through_the_episode_file(flights, tmp_path):
    ep, _ = flights["estimate"]
    write_episode(tmp_path / "e.h5", ep)
    back, _ = read_episode(tmp_path / "e.h5")
    np.testing.assert_array_equal(back.estimate, ep.estimate)
    write_episode(tmp_path / "g.h5", flights["ground_truth"][0])
    assert read_episode(tmp_path / "g.h5")[0].estimate is None


def test_dagger_learns_from_what_the_network_saw(flights):
    from bulletrace.control.dda_inputs import state_features
    from bulletrace.learning.dagger_data import DaggerData

    ep, _ = flights["estimate"]
    data = DaggerData("none", history=1)
    data.add_episode(ep)
    x = data._data()["state"]  # every row's state features
    np.testing.assert_allclose(x, state_features(ep.estimate, ep.reference, False), rtol=1e-6)
    assert not np.allclose(x, state_features(ep.state, ep.reference, False), rtol=1e-6)


def test_bad_state_source_is_refused_by_name():
    with pytest.raises(ValueError, match="state_source = 'gps'"):
        RolloutConfig(state_source="gps").validate(500.0, {})
    with pytest.raises(ValueError, match="kinematic replay has no sensors"):
        RolloutConfig(state_source="estimate", kinematic=True).validate(500.0, {})
    with pytest.raises(ConfigError, match="state_source"):
        CollectConfig(state_source="gps").validate()
    with pytest.raises(ConfigError, match="state_source"):
        CollectConfig(mode="replay", camera=True, state_source="estimate").validate()
    with pytest.raises(ConfigError, match="state_source"):
        EvalConfig(state_source="truth").validate()


def test_cli_choices_are_the_rollouts_state_sources():
    from bulletrace.commands.cli import CHOICES
    from bulletrace.flights.rollout import STATE_SOURCES

    assert CHOICES["state_source"] == STATE_SOURCES
