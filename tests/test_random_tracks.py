"""Flights on random tracks: the tracks and laps written where the tools look, the summary, re-runs."""

import json

import pytest

from bulletrace.evaluation.generalisation import fly_random_tracks
from bulletrace.trajectory import lap_dir


def test_expert_on_a_random_track_and_honest_reruns(tmp_path):
    s = fly_random_tracks(tmp_path, n=1, seed=3, gates=6, progress=False)
    (row,) = json.loads((tmp_path / "results.json").read_text())["tracks"]
    assert row["generated"] and row["track"] == "random_loop_3"
    track = tmp_path / "tracks" / "random_loop_3.yaml"
    assert track.exists() and (lap_dir(track) / "test_00.csv").exists()
    assert s["flights"] == row["flights"] == 1 and s["successes"] == row["successes"]
    assert 1 <= row["gates_mean"] <= 6 and s["gates_fraction"] == pytest.approx(row["gates_mean"] / 6)
    # The same run again flies nothing new and gives the same summary; other settings are refused.
    assert fly_random_tracks(tmp_path, n=1, seed=3, gates=6, progress=False) == s
    with pytest.raises(ValueError, match="other settings"):
        fly_random_tracks(tmp_path, n=2, seed=3, gates=6, progress=False)
    with pytest.raises(ValueError, match="at least one track"):
        fly_random_tracks(tmp_path / "x", n=0)
