"""The perception ladder's inputs and the line teacher: known geometry, noise of the stated size,
the same values live and from a recorded flight."""

import numpy as np
import pytest

from bulletrace.config import ConfigError
from bulletrace.control.dda import STATE_DIM, DDAConfig
from bulletrace.control.mpc import MPCConfig, MPCExpert
from bulletrace.control.privileged import PRIVILEGED, PrivilegedInput, privileged_dim, privileged_features
from bulletrace.control.teachers import LineTeacher, next_progress
from bulletrace.geometry import quat_from_yaw
from bulletrace.sim.track import load_track
from bulletrace.trajectory import lap_dir, load_lap
from bulletrace.types import Observation

pytestmark = pytest.mark.unit


def _before_gate(track, i: int, dist: float, n: int = 1):
    """n states ``dist`` m before gate i on its axis, facing it (body x towards the gate)."""
    g = track.spec.gates[i]
    yaw = float(np.radians(g.yaw_deg))
    state = np.zeros((n, 13))
    state[:, :3] = np.asarray(g.position) - dist * np.array([np.cos(yaw), np.sin(yaw), 0.0])
    state[:, 3:7] = quat_from_yaw(yaw)
    return state


def test_exact_rungs_see_the_gate_where_it_is():
    track = load_track("flat")
    state = _before_gate(track, 2, 4.0)
    ref = state.copy()
    ref[:, :3] += [0.3, -0.2, 0.1]
    rng = np.random.default_rng(0)
    np.testing.assert_allclose(privileged_features("gate", track, np.array([2]), state, ref, rng)[0],
                               [4.0, 0.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(privileged_features("bearing", track, np.array([2]), state, ref, rng)[0],
                               [1.0, 0.0, 0.0], atol=1e-6)
    assert privileged_features("none", track, np.array([2]), state, ref, rng).shape == (1, 0)


def test_noise_has_the_stated_size():
    """gate10: range 10 % RMS, direction 2° RMS; loc10: the map's position error is that
    measurement's error, centred on p − p_ref (here 0.3, −0.2, 0.1 m)."""
    track = load_track("flat")
    n = 20000
    state = _before_gate(track, 5, 6.0, n)
    ref = state.copy()
    ref[:, :3] -= [0.3, -0.2, 0.1]
    rng = np.random.default_rng(1)
    c = privileged_features("gate10", track, np.full(n, 5), state, ref, rng)
    r = np.linalg.norm(c, axis=1)
    assert np.std(r / 6.0) == pytest.approx(0.10, abs=0.005)
    angle = np.degrees(np.arccos(np.clip(c[:, 0] / r, -1, 1)))
    assert np.sqrt(np.mean(angle ** 2)) == pytest.approx(2.0, abs=0.1)
    loc = privileged_features("loc10", track, np.full(n, 5), state, ref, rng)
    np.testing.assert_allclose(np.median(loc, axis=0), [0.3, -0.2, 0.1], atol=0.02)


def test_unknown_rung_is_refused_with_its_name():
    with pytest.raises(ValueError, match="'gate99'"):
        privileged_dim("gate99")
    with pytest.raises(ConfigError, match="privileged"):
        DDAConfig(branch="none", privileged="corner").validate()
    assert DDAConfig(branch="none", privileged="loc10").state_dim == STATE_DIM + 3
    assert set(PRIVILEGED) >= {"gate", "gate10", "gate30", "bearing", "bearing3", "loc10", "loc30"}


def test_live_input_needs_the_track_and_the_race():
    track = load_track("flat")
    live = PrivilegedInput("gate")
    state = _before_gate(track, 0, 3.0)[0]
    with pytest.raises(ValueError, match="needs the track"):
        live(state, state, 0)
    live.track = track
    np.testing.assert_allclose(live(state, state, 0), [3.0, 0.0, 0.0], atol=1e-5)


def test_line_teacher_tracks_the_nearest_point_not_the_clock():
    """A drone 0.15 s behind the line (in space) is given the line's time at its position."""
    track = load_track("flat")
    line = load_lap(lap_dir("flat") / "test_00.csv", track)
    teacher = LineTeacher(MPCExpert(MPCConfig()), line)
    teacher.reset()
    for t in np.arange(1.0, 2.0, 0.04):
        state = np.zeros(13)
        state[:3] = line.sample(t - 0.15).p[0] + [0.0, 0.0, 0.2]  # late, and 0.2 m above the line
        state[3] = 1.0
        teacher.act(Observation(float(t), state))
    assert teacher.tau == pytest.approx(t - 0.15, abs=0.01)
    assert teacher.last_success and np.all(np.isfinite(teacher.expert.last_result.command))
    assert teacher.errors[-1] == pytest.approx(0.2, abs=0.02)
    assert next_progress(1.0, line.sample(1.3).p[0], line) == pytest.approx(1.3, abs=0.006)


@pytest.mark.integration
def test_a_rung_sees_in_flight_what_its_training_rows_hold():
    """The live controller's state inputs (exact gate rung) equal DaggerData's rows built from the
    recorded flight: next gate from the race, the same function, at every network tick."""
    from bulletrace.control.controller import DDAController
    from bulletrace.control.dda import DDANet
    from bulletrace.flights.rollout import RolloutConfig, rollout
    from bulletrace.learning.dagger_data import DaggerData
    from bulletrace.sim.world import World, WorldConfig

    track = load_track("flat")
    lap = load_lap(lap_dir("flat") / "train_00.csv", track)
    seen = []

    class Recording(DDAController):
        def step_inputs(self, obs):
            item = super().step_inputs(obs)
            seen.append(item["state"])
            return item

    ctrl = Recording(DDANet(DDAConfig(branch="none", privileged="gate")))
    ctrl.use_track(track)
    world = World(track, WorldConfig(camera=None))
    expert = MPCExpert(MPCConfig(rate_hz=ctrl.rate_hz))
    ep = rollout(world, ctrl, lap, expert=expert, config=RolloutConfig(record_hz=ctrl.rate_hz, camera_hz=None,
                                                                           duration=2.5),
                 mixer=lambda t, pc, ec, obs: (ec, True))
    world.close()
    assert ep.gates_passed >= 2  # the next gate changes during the flight
    data = DaggerData("none", 8, privileged="gate", tracks={"": track})
    data.add_episode(ep, name="e")
    rows = data._data()["state"]
    n = min(len(seen), len(rows))
    assert n >= 50
    np.testing.assert_allclose(rows[:n], np.array(seen[:n]), atol=1e-4)


def test_dead_reckoning_carries_the_estimate_while_the_gate_is_out_of_view():
    """loc10v facing away from the gate: no measurement, the start point moved by v dt (exact for a
    constant velocity); facing it: the noisy map position (within a few noise sigmas)."""
    track = load_track("flat")
    away = _before_gate(track, 0, 4.0, 20)
    away[:, 3:7] = [0.0, 0.0, 0.0, 1.0]  # yawed 180° from +x... then check the gate is not in view
    v = np.array([1.0, -0.5, 0.2])
    t = np.arange(20) * 0.04
    away[:, :3] = away[0, :3] + t[:, None] * v
    away[:, 7:10] = v
    ref = away.copy()
    ref[:, :3] = away[0, :3]
    from bulletrace.sim.camera_model import CameraModel

    cam = CameraModel()
    uv, front = cam.project(np.asarray(track.spec.gates[0].position)[None], away[0, :3], away[0, 3:7])
    facing_away = not (front[0] and cam.in_image(uv)[0])
    out = privileged_features("loc10v", track, np.zeros(20, int), away, ref, np.random.default_rng(0), t, {})
    if facing_away:
        np.testing.assert_allclose(out, t[:, None] * v, atol=1e-5)
    toward = _before_gate(track, 0, 4.0, 20)
    seen = privileged_features("loc10v", track, np.zeros(20, int), toward, toward, np.random.default_rng(0), t, {})
    assert np.all(np.abs(seen) < 4 * 0.4 + 1e-6)  # 10 % of 4 m range, 2° of bearing
    assert np.std(seen[:, 0]) > 0.05  # measured every tick, so noisy
    with pytest.raises(ValueError, match="carries a state"):
        privileged_features("loc10v", track, np.zeros(1, int), toward[:1], toward[:1], np.random.default_rng(0))
    assert facing_away


def test_training_rows_use_what_the_gate_front_end_measured():
    """A flight flown with GateNet carries its measurements; DaggerData builds the rung's rows from
    them (the latest frame's at each row), not from the simulator."""
    from bulletrace.learning.dagger_data import DaggerData
    from bulletrace.types import Episode

    track = load_track("flat")
    n = 6
    state = _before_gate(track, 0, 5.0, n)
    ref = state.copy()
    t = np.arange(n) * 0.04
    frame_t = t[::2]  # a frame every other row
    measured = np.array([[4.0, 0.5, 0.0], [3.0, -0.5, 0.2], [2.0, 0.0, 0.1]], dtype=np.float32)
    ep = Episode(t=t, state=state, reference=ref, command=np.zeros((n, 4)), expert_command=np.ones((n, 4)),
                 policy_command=np.zeros((n, 4)), expert_acting=np.ones(n, bool), frame_t=frame_t, frames=None,
                 events={"gate_times": []}, label_fresh=np.ones(n, bool), solve_ok=np.ones(n, bool),
                 front_end={"gate": measured, "gate_visible": np.ones(3, bool)})
    data = DaggerData("none", 2, privileged="gate10", tracks={"": track})
    data.add_episode(ep, name="e")
    rows = data._data()["state"][:, -3:]
    np.testing.assert_allclose(rows, measured[[0, 0, 1, 1, 2, 2]], atol=1e-6)
