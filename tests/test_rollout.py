"""The rollout loop: component rates on the simulation clock, recording, stopping."""

import math

import numpy as np
import pytest

from bulletrace.bench import HoverPolicy
from bulletrace.camera import CameraConfig
from bulletrace.control.pilot import Waypoint, WaypointPilot
from bulletrace.rollout import RolloutConfig, rollout
from bulletrace.track import load_track
from bulletrace.world import QuadState, World, WorldConfig


class CountingPolicy(HoverPolicy):
    def __init__(self, rate_hz):
        super().__init__(rate_hz)
        self.calls, self.images = [], 0

    def reset(self):
        self.calls, self.images = [], 0

    def act(self, obs):
        self.calls.append(obs.t)
        self.images += bool(obs.new_image)
        return super().act(obs)


@pytest.fixture(scope="module")
def world():
    tr = load_track("flat")
    tr.spec.scenery.props = 0
    w = World(tr, WorldConfig(camera=CameraConfig(width=64, height=48)))
    yield w
    w.close()


def test_rates_follow_the_simulation_clock(world):
    pol = CountingPolicy(25.0)
    ep = rollout(world, pol, initial_state=QuadState.hover([10.0, 0.0, 3.0]),
                 config=RolloutConfig(duration=2.0, camera_hz=15.0, record_hz=100.0))
    assert len(ep.t) == 201 and np.allclose(np.diff(ep.t), 0.01)
    assert len(ep.frame_t) == 31
    # Each frame falls on the physics step nearest its ideal time k/15 s.
    assert np.abs(ep.frame_t - np.arange(31) / 15).max() <= 0.5 / 500 + 1e-9
    assert ep.frames.shape == (31, 48, 64, 3)
    assert len(pol.calls) == 51 and np.allclose(np.diff(pol.calls), 0.04)
    assert pol.images == 31  # every frame reached the policy once
    assert np.isnan(ep.expert_command).all() and np.isnan(ep.reference).all()
    assert abs(ep.state[-1, 2] - 3.0) < 0.02


def test_expert_labels_and_mixer(world):
    pol, expert = CountingPolicy(25.0), CountingPolicy(20.0)
    calls = []

    def mixer(t, pc, ec):
        calls.append(t)
        return (ec, True) if t < 0.5 else (pc, False)

    ep = rollout(world, pol, expert=expert, mixer=mixer, initial_state=QuadState.hover([10.0, 0.0, 3.0]),
                 config=RolloutConfig(duration=1.0, camera_hz=None))
    assert len(expert.calls) == 21 and np.allclose(np.diff(expert.calls), 0.05)
    assert ep.expert_acting[ep.t < 0.5].all() and not ep.expert_acting[ep.t > 0.55].any()
    assert np.isfinite(ep.expert_command).all()


def test_stops_at_collision_and_records_the_end(world):
    ep = rollout(world, HoverPolicy(), initial_state=QuadState.hover([10.0, 0.0, 1.0]),
                 config=RolloutConfig(duration=2.0, camera_hz=None))
    assert ep.events["collision"] is None and ep.t[-1] == pytest.approx(2.0)  # hovering at 1 m is fine

    # Now fall: zero thrust.
    class Off(HoverPolicy):
        def act(self, obs):
            return np.zeros(4)

    ep = rollout(world, Off(), initial_state=QuadState.hover([10.0, 0.0, 1.0]),
                 config=RolloutConfig(duration=5.0, camera_hz=None))
    assert ep.events["collision"] == "floor"
    assert ep.t[-1] < 0.6 and ep.state[-1, 2] < 0.2
    assert not ep.success


def test_waypoint_pilot_passes_gate_zero(world):
    tr = world.track
    g, n, yaw = tr.positions[0], tr.normals[0], float(tr.yaws[0])
    pilot = WaypointPilot([Waypoint(tuple(g - 2 * n), yaw), Waypoint(tuple(g + 4 * n), yaw)])
    ep = rollout(world, pilot, initial_state=QuadState.hover(g - 6 * n, yaw),
                 config=RolloutConfig(duration=6.0, camera_hz=None))
    assert ep.events["collision"] is None
    assert ep.gates_passed == 1 and ep.events["next_gate"] == 1
    assert not math.isnan(ep.events["gate_times"][0])


def test_rates_above_physics_or_not_positive_are_refused(world):
    with pytest.raises(ValueError, match="record_hz"):
        rollout(world, HoverPolicy(), initial_state=QuadState.hover([10.0, 0.0, 3.0]),
                config=RolloutConfig(duration=0.1, record_hz=1000.0, camera_hz=None))
    with pytest.raises(ValueError, match="camera_hz"):
        rollout(world, HoverPolicy(), initial_state=QuadState.hover([10.0, 0.0, 3.0]),
                config=RolloutConfig(duration=0.1, camera_hz=-15.0))


def test_policy_cannot_edit_the_recorded_frame(world):
    class Scribbler(HoverPolicy):
        def act(self, obs):
            if obs.image is not None:
                obs.image[0, 0] = 0  # an in-place edit would change the dataset
            return super().act(obs)

    with pytest.raises(ValueError, match="read-only"):
        rollout(world, Scribbler(), initial_state=QuadState.hover([10.0, 0.0, 3.0]),
                config=RolloutConfig(duration=0.2, camera_hz=15.0))
