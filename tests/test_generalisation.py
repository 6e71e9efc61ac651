"""Beyond the paper's single track: DAgger on a mix of the flat laps and random tracks, and the
generalisation study's three conditions (flat on ground truth, flat on the estimate, unseen tracks)."""

import json

import numpy as np
import pytest

from bulletrace.dataset import read_episode
from bulletrace.evaluation.generalisation import generalisation, generalisation_table, make_random_tracks
from bulletrace.learning.dagger import train_dagger
from bulletrace.learning.dagger_config import preset_config
from bulletrace.sim.track import load_track
from bulletrace.trajectory import lap_dir, load_lap, reference_state


@pytest.fixture(scope="module")
def random_track(tmp_path_factory):
    (row,) = make_random_tracks(tmp_path_factory.mktemp("tracks"), 1, 10001, gates=6, splits={"train": 1, "test": 1})
    assert row["generated"], row
    return row["path"]


def test_dagger_flies_the_extra_tracks_laps(random_track, tmp_path):
    cfg = preset_config("tiny", "none", extra_tracks=[random_track], val_laps=["train_00"])
    train_dagger(cfg, tmp_path, workers=1, progress=False)
    index = json.loads((tmp_path / "flights" / "index.json").read_text())
    own, extra = index["r0_000"], index["r0_001"]  # the laps interleave: the flat lap, then the random track's
    assert "track" not in own and extra["track"] == random_track
    ep, _ = read_episode(tmp_path / "flights" / "r0_001.h5", frames=False)
    lap = load_lap(lap_dir(random_track) / f"{extra['lap']}.csv", load_track(random_track))
    i = len(ep.t) // 2
    np.testing.assert_allclose(ep.reference[i], reference_state(lap, float(ep.t[i])), atol=1e-9)
    assert ep.meta["track"] == load_track(random_track).name
    # train_00 of the random track is not a validation lap: only the flat track's is.
    log = json.loads((tmp_path / "log.json").read_text())["rounds"][0]
    assert log["samples_val"] > 0 and log["samples_train"] > 0


def test_generalisation_study_on_the_expert(random_track, tmp_path):
    folder = tmp_path / "g"
    res = generalisation(folder, {"expert": "expert"}, n_tracks=1, seed=5, progress=False, flat_laps=["test_04"],
                         size=(160, 120))
    r = res["controllers"]["expert"]
    for cond in ("flat_ground_truth", "flat_estimate"):
        assert r[cond]["flights"] == 1 and r[cond]["successes"] == 1 and r[cond]["gates_fraction"] == 1.0
    assert r["unseen"]["flights"] == r["unseen_tracks"] == 1 and r["unseen"]["ci95"][1] > 0
    assert json.loads((folder / "generalisation.json").read_text()) == json.loads(json.dumps(res))
    text = generalisation_table(res)
    assert "1/1 = 100 %" in text and "1 unseen random track " in text
    # the estimate flight is the ground-truth flight's, on the EKF: same seed, same start
    gt, _ = read_episode(next((folder / "flat_ground_truth" / "expert" / "flights").glob("*.h5")), frames=False)
    est, _ = read_episode(next((folder / "flat_estimate" / "expert" / "flights").glob("*.h5")), frames=False)
    np.testing.assert_array_equal(gt.state[0], est.state[0])
    assert gt.estimate is None and est.estimate is not None
