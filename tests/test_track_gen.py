"""Random tracks: reproducible from the seed, valid, within the configured ranges, lap-feasible."""

import dataclasses

import numpy as np
import pytest
import yaml
from helpers import tool

from bulletrace.config import ConfigError
from bulletrace.sim.track import load_track
from bulletrace.trajectory import check_feasibility, load_lap
from bulletrace.trajectory.track_gen import TrackGenConfig, generate_track, load_track_gen_config, write_track

# Short settings: 6 gates and a brief racing-line optimisation keep each track to ~1-2 s.
FAST = TrackGenConfig(n_gates=6, plan_max_iter=4)


def test_same_seed_same_track_other_seed_other_track():
    a = generate_track(FAST, 11)
    b = generate_track(FAST, 11)
    c = generate_track(FAST, 12)
    assert a.spec == b.spec
    assert a.lap.meta["lap_time"] == b.lap.meta["lap_time"]
    assert a.spec.gates != c.spec.gates


def _check_track(gen, cfg, tmp_path):
    # Written and loaded back through the track-file validation.
    track = write_track(gen, cfg, tmp_path / f"{gen.spec.name}.yaml")
    assert track.n_gates == cfg.n_gates
    xy = track.positions[:, :2]
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2)[np.triu_indices(cfg.n_gates, 1)]
    assert d.min() >= cfg.min_spacing
    lo, hi = cfg.height_range
    assert np.all((track.positions[:, 2] >= lo) & (track.positions[:, 2] <= hi))
    lo, hi = cfg.size_range
    assert np.all((track.sizes >= lo) & (track.sizes <= hi))
    # Yaw along the direction of travel: each gate faces from its predecessor towards its successor.
    for i in range(cfg.n_gates):
        chord = track.positions[(i + 1) % cfg.n_gates] - track.positions[i - 1]
        assert chord @ track.normals[i] > 0.9 * np.linalg.norm(chord[:2]), i
    # The generator's lap is feasible on the written track (all gates in order, within the limits).
    report = check_feasibility(gen.lap, track)
    assert report.ok, report.violations
    assert report.gates_passed == cfg.n_gates


@pytest.mark.parametrize("seed,shape", [(0, "loop"), (1, "loop"), (2, "figure_eight"), (3, "figure_eight"),
                                        (4, "loop")])
def test_generated_tracks_are_valid_and_feasible(tmp_path, seed, shape):
    cfg = dataclasses.replace(FAST, shape=shape)
    _check_track(generate_track(cfg, seed), cfg, tmp_path)


def test_default_ten_gate_track_with_laps(tmp_path):
    cfg = TrackGenConfig()
    gen = generate_track(cfg, 0)
    _check_track(gen, cfg, tmp_path)
    track = write_track(gen, cfg, tmp_path / "t.yaml", tmp_path / "laps", {"train": 1, "test": 0})
    lap = load_lap(tmp_path / "laps" / "train_00.csv", track)
    assert len(lap.gate_times) == 10
    assert yaml.safe_load((tmp_path / "t.yaml").read_text())["name"] == gen.spec.name


def test_bounded_retries_end_in_a_clear_error():
    # One draw only, and a spacing that draw (seed 0) does not meet.
    cfg = dataclasses.replace(FAST, max_attempts=1, min_spacing=12.0)
    with pytest.raises(RuntimeError, match=r"no valid, lap-feasible track in 1 draws from seed 0.*min_spacing"):
        generate_track(cfg, 0)


@pytest.mark.parametrize("change,field,expected", [
    ({"n_gates": 2}, "n_gates", "an integer in [3"),
    ({"shape": "square"}, "shape", "'loop' or 'figure_eight'"),
    ({"size_range": (3.0, 2.0)}, "size_range", "low <= high"),
    ({"height_range": (1.0, 3.0)}, "height_range", "fit between the floor"),
    ({"min_spacing": 30.0}, "min_spacing", "gates fit along a path"),
    ({"wall_margin": 20.0}, "wall_margin", "smaller than half"),
    ({"lap_time_factor": 0.9}, "lap_time_factor", ">= 1"),
    ({"max_attempts": 0}, "max_attempts", "an integer in [1"),
    ({"radial_jitter": float("nan")}, "radial_jitter", "[0, 0.9]"),
])
def test_bad_generator_config_is_a_config_error(change, field, expected):
    with pytest.raises(ConfigError) as e:
        generate_track(dataclasses.replace(TrackGenConfig(), **change), 0)
    assert e.value.field == field
    assert expected in e.value.expected


def test_bad_generator_yaml_names_file_and_field(tmp_path):
    path = tmp_path / "gen.yaml"
    path.write_text(yaml.safe_dump({"n_gates": 8, "size_range": [2.0, "big"]}))
    with pytest.raises(ConfigError) as e:
        load_track_gen_config(path)
    assert e.value.field == "size_range[1]" and str(path) in str(e.value)
    path.write_text(yaml.safe_dump({"arena": {"x": [10, -10]}}))
    with pytest.raises(ConfigError, match=r"arena\.x"):
        load_track_gen_config(path)
    path.write_text(yaml.safe_dump({"n_gates": 8, "shape": "figure_eight", "height_range": [2.5, 3.5]}))
    cfg = load_track_gen_config(path)
    assert cfg.n_gates == 8 and cfg.shape == "figure_eight" and cfg.height_range == (2.5, 3.5)




def test_make_track_tool_writes_a_loadable_track(tmp_path, capsys):
    from bulletrace.commands import cli

    make_track = tool("make_track")
    cfg = tmp_path / "gen.yaml"
    cfg.write_text(yaml.safe_dump({"n_gates": 6, "plan_max_iter": 4}))
    out = tmp_path / "t.yaml"
    argv = ["--seed", "3", "--config", str(cfg), "--out", str(out)]
    assert cli.run(make_track.main, make_track.build_parser(), argv) == 0
    assert load_track(out).n_gates == 6
    assert cli.run(make_track.main, make_track.build_parser(), ["--gates", "2", "--out", str(tmp_path / "u.yaml")]) == 2
    assert "n_gates" in capsys.readouterr().err
    assert not (tmp_path / "u.yaml").exists()


def test_make_track_tool_puts_laps_where_every_tool_looks(tmp_path):
    """bulletrace make-track --out DIR/mine.yaml writes the laps to DIR/laps/mine (the one rule), whatever
    the track's name, and the lap tools find them from the track file alone."""
    import subprocess
    import sys
    from pathlib import Path

    from bulletrace.flights.laps import select_laps

    out = tmp_path / "mine.yaml"
    res = subprocess.run([sys.executable, "-m", "bulletrace", "make-track", "--seed", "1", "--gates", "6",
                          "--name", "other_name", "--out", str(out), "--train", "1"],
                         capture_output=True, text=True, cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    assert (tmp_path / "laps" / "mine" / "train_00.csv").exists() and not (tmp_path / "laps" / "other_name").exists()
    assert [Path(e["file"]).stem for e in select_laps(str(out), ["train"])] == ["train_00"]
