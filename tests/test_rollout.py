"""The rollout loop: component rates on the simulation clock, recording, stopping."""

import math
import time

import numpy as np
import pytest
from helpers import HoverPolicy

from bulletrace.control.pilot import Waypoint, WaypointPilot
from bulletrace.flights.rollout import WALL_PARTS, RolloutConfig, rollout
from bulletrace.sim.camera import CameraConfig
from bulletrace.sim.track import load_track
from bulletrace.sim.world import QuadState, World, WorldConfig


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


class YawPolicy(CountingPolicy):
    """Hover thrust with a constant yaw rate, so the executed command shows in the flight."""

    def __init__(self, rate_hz, yaw_rate):
        super().__init__(rate_hz)
        self.yaw_rate = yaw_rate

    def act(self, obs):
        super().act(obs)
        return np.array([9.81, 0.0, 0.0, self.yaw_rate])


def test_expert_labels_and_mixer(world):
    pol, expert = YawPolicy(25.0, +1.0), YawPolicy(20.0, -1.0)
    seen = []

    def mixer(t, pc, ec, obs):
        seen.append((t, pc.copy(), ec.copy()))
        return (ec, True) if t < 0.5 else (pc, False)

    ep = rollout(world, pol, expert=expert, mixer=mixer, initial_state=QuadState.hover([10.0, 0.0, 3.0]),
                 config=RolloutConfig(duration=1.0, camera_hz=None))
    assert len(expert.calls) == 21 and np.allclose(np.diff(expert.calls), 0.05)
    # The mixer saw both commands, each the right one.
    assert all(pc[3] == 1.0 and ec[3] == -1.0 for _, pc, ec in seen)
    early, late = ep.t < 0.5 - 1e-9, ep.t > 0.52
    assert ep.expert_acting[early].all() and not ep.expert_acting[late].any()
    # What was executed is the chosen command, and the drone turned accordingly.
    np.testing.assert_array_equal(ep.command[early, 3], -1.0)
    np.testing.assert_array_equal(ep.command[late, 3], 1.0)
    np.testing.assert_array_equal(ep.policy_command[:, 3], 1.0)
    np.testing.assert_array_equal(ep.expert_command[:, 3], -1.0)
    wz = ep.state[:, 12]
    assert wz[(ep.t > 0.3) & (ep.t < 0.5)].max() < -0.8  # yawing right under the expert
    assert wz[ep.t > 0.8].min() > 0.8  # and left under the policy
    # Labels: fresh exactly on the expert's 20 Hz ticks (rows every 10 ms), solve_ok without a solver.
    fresh_t = ep.t[ep.label_fresh]
    np.testing.assert_allclose(fresh_t, np.arange(len(fresh_t)) * 0.05, atol=1e-9)
    assert len(fresh_t) == 21 and ep.solve_ok.all()


def test_policy_is_told_what_was_executed(world):
    class Recorder(YawPolicy):
        def act(self, obs):
            self.executed.append(obs.executed.copy())
            return super().act(obs)

        def reset(self):
            super().reset()
            self.executed = []

    pol, expert = Recorder(25.0, 0.5), YawPolicy(25.0, -0.5)
    rollout(world, pol, expert=expert, mixer=lambda t, pc, ec, obs: (ec, True) if t < 0.2 else (pc, False),
            initial_state=QuadState.hover([10.0, 0.0, 3.0]), config=RolloutConfig(duration=0.5, camera_hz=None))
    executed = np.array(pol.executed)[:, 3]
    # Tick k sees what ran since tick k-1: hover before the first, the expert's up to 0.2 s, then its own.
    assert executed[0] == 0.0
    np.testing.assert_array_equal(executed[1:6], -0.5)
    np.testing.assert_array_equal(executed[7:], 0.5)


class FrameCounter:
    """A front end that reports the frame's time and mean grey level."""

    name = "counter"

    def reset(self, rng):
        self.draw = rng.integers(0, 1000)

    def __call__(self, image, t):
        return {"t": np.array(t), "grey": np.array(image.mean(), np.float32), "draw": np.array(self.draw)}


def test_front_end_runs_in_the_loop_and_is_recorded(world):
    seen = []

    class Looker(CountingPolicy):
        def act(self, obs):
            seen.append((obs.t, float(obs.front_end["t"]), float(obs.front_end["grey"])))
            return super().act(obs)

    rc = RolloutConfig(duration=1.0, camera_hz=15.0, keep_frames=False)
    ep = rollout(world, Looker(25.0), initial_state=QuadState.hover([10.0, 0.0, 3.0]), config=rc,
                 front_end=FrameCounter(), rng=np.random.default_rng(7))
    assert ep.frames is None and len(ep.frame_t) == 16  # frame times kept without the frames
    np.testing.assert_allclose(ep.front_end["t"], ep.frame_t)
    assert ep.front_end["grey"].shape == (16,) and (ep.front_end["grey"] > 0).all()
    assert (ep.front_end["draw"] == np.random.default_rng(7).integers(0, 1000)).all()  # the episode's rng
    # Each control tick saw the output of the latest frame at or before it.
    for t, ft, grey in seen:
        k = ep.frame_index(t)
        assert ft == pytest.approx(ep.frame_t[k]) and grey == pytest.approx(ep.front_end["grey"][k])
    with pytest.raises(ValueError, match="needs the camera"):
        rollout(world, Looker(25.0), initial_state=QuadState.hover([10.0, 0.0, 3.0]),
                config=RolloutConfig(duration=0.1, camera_hz=None), front_end=FrameCounter())


def test_the_flight_says_where_its_wall_time_went(world, tmp_path):
    """Episode.wall_s: seconds per part, each part timed where it ran (a part that did not run: 0),
    together no more than the call took; not stored with the episode."""
    class Sleeper(FrameCounter):
        def __call__(self, image, t):
            time.sleep(0.002)
            return super().__call__(image, t)

    rc = RolloutConfig(duration=1.0, camera_hz=10.0, keep_frames=False)
    start = time.perf_counter()
    ep = rollout(world, CountingPolicy(25.0), initial_state=QuadState.hover([10.0, 0.0, 3.0]), config=rc,
                 front_end=Sleeper())
    took = time.perf_counter() - start
    assert sorted(ep.wall_s) == sorted(WALL_PARTS)
    assert ep.wall_s["front_end"] >= 0.002 * len(ep.frame_t)  # 11 frames, each slept 2 ms
    assert ep.wall_s["render"] > 0 and ep.wall_s["physics"] > 0 and ep.wall_s["policy"] > 0
    assert ep.wall_s["expert"] == 0.0  # no expert
    assert sum(ep.wall_s.values()) <= took
    from bulletrace.dataset import read_episode, write_episode

    write_episode(tmp_path / "ep.h5", ep)
    assert read_episode(tmp_path / "ep.h5")[0].wall_s == {}  # a measurement of this run, not of the flight
    blind = rollout(world, CountingPolicy(25.0), initial_state=QuadState.hover([10.0, 0.0, 3.0]),
                    config=RolloutConfig(duration=0.2, camera_hz=None))
    assert blind.wall_s["render"] == 0.0 and blind.wall_s["front_end"] == 0.0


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


def test_finish_hold_flies_on_after_the_lap_with_the_finish_events(world):
    """A kinematic replay of a lap: by default it stops at the finish; with finish_hold_s it goes on
    that long, and the events (gates, lap time) stay those of the finish."""
    from bulletrace.trajectory import lap_dir, load_lap

    lap = load_lap(lap_dir("flat") / "train_00.csv", world.track)
    pol = HoverPolicy()
    base = dict(record_hz=25.0, camera_hz=None, kinematic=True, extra_time=1.0)
    plain = rollout(world, pol, lap, config=RolloutConfig(**base))
    held = rollout(world, pol, lap, config=RolloutConfig(**base, finish_hold_s=0.5))
    assert plain.success and held.success
    t_finish = plain.t[-1]
    assert plain.events["gate_times"][-1] <= t_finish + 1e-9
    assert held.t[-1] == pytest.approx(t_finish + 0.5, abs=0.05)
    assert held.events["gate_times"] == plain.events["gate_times"]
    assert held.events["lap_time"] == pytest.approx(plain.events["lap_time"])
    with pytest.raises(ValueError, match="finish_hold_s"):
        rollout(world, pol, lap, config=RolloutConfig(**base, finish_hold_s=-1.0))


def test_a_finish_hold_ends_before_the_arena_wall(world):
    """The expert flies test_00, then on along the lap's straight lead-out towards the arena's wall
    (about 1.2 s after the finish): the hold stops 0.3 s (at its speed) and 0.5 m before the wall
    instead of flying the video into it; the flight counts as a success with its lap time."""
    from bulletrace.control.mpc import MPCExpert
    from bulletrace.trajectory import lap_dir, load_lap

    lap = load_lap(lap_dir("flat") / "test_00.csv", world.track)
    expert = MPCExpert()
    ep = rollout(world, expert, lap, expert=expert,
                 config=RolloutConfig(record_hz=25.0, camera_hz=None, extra_time=3.0, finish_hold_s=3.0))
    assert ep.events.get("collision_after_finish") is None and ep.events["collision"] is None
    assert ep.success and len(ep.events["gate_times"]) == 10
    assert ep.events["lap_time"] == pytest.approx(lap.lap_time, abs=0.3)
    arena = world.track.arena
    assert arena.contains(ep.state[-1, :3], margin=0.3)
    speed = np.linalg.norm(ep.state[-1, 7:10])
    gap = min(np.min(ep.state[-1, :3] - arena.low), np.min(arena.high - ep.state[-1, :3]))
    assert gap < 0.5 + 0.3 * speed + 0.5, "it stopped near the wall, not long before"
    assert ep.t[-1] - ep.events["gate_times"][-1] > 0.5  # it flew on after the last gate
