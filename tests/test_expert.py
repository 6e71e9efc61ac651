"""The MPC expert flies reference laps in the PyBullet world (motor lag on): a small version of
``bulletrace check-expert`` (which flies all 36 laps, and each 10 times perturbed)."""

import numpy as np
import pytest

from bulletrace.control.mpc import MPCExpert
from bulletrace.flights.laps import perturbed_start
from bulletrace.flights.rollout import RolloutConfig, rollout
from bulletrace.sim.track import load_track
from bulletrace.sim.world import World, WorldConfig
from bulletrace.trajectory import check_feasibility, lap_dir, load_lap


def fly(track_name: str, lap: str, rng=None):
    track = load_track(track_name)
    ref = load_lap(lap_dir(track_name) / f"{lap}.csv", track)
    with World(track, WorldConfig(camera=None)) as w:
        assert w.cfg.quadrotor.motor_tau > 0
        start = perturbed_start(ref, rng, 0.2, 0.5) if rng is not None else None
        ep = rollout(w, MPCExpert(), reference=ref, initial_state=start, config=RolloutConfig(camera_hz=None))
    return ep, ref


@pytest.mark.parametrize("track,lap", [("flat", "train_13"), ("flat", "test_11"), ("tight", "train_02")])
def test_expert_flies_lap_through_all_gates(track, lap):
    ep, ref = fly(track, lap)
    err = ep.position_error()
    assert ep.success, ep.events
    assert ep.gates_passed == load_track(track).n_gates
    assert np.mean(err) <= 0.3 and np.max(err) <= 1.0, (np.mean(err), np.max(err))
    assert ep.events["policy_failures"] == 0
    # The flown lap time matches the reference's within a few hundredths of a second.
    assert abs(ep.events["lap_time"] - ref.lap_time) < 0.05


def test_expert_recovers_from_perturbed_starts():
    rng = np.random.default_rng(7)
    for _ in range(2):
        ep, _ = fly("flat", "train_00", rng)
        assert ep.success, ep.events


def test_stored_laps_are_feasible_with_margin():
    track = load_track("flat")
    for name in ("train_13", "test_14"):  # the two fastest laps
        rep = check_feasibility(load_lap(lap_dir("flat") / f"{name}.csv", track), track)
        assert rep.ok, rep.violations
        assert rep.thrust_max <= 0.9 * 21.7 + 1e-6 and rep.min_frame_clearance >= 0.3
        assert np.max(rep.rate_max) <= 0.9 * 6.0 + 1e-6 and rep.gates_passed == track.n_gates
