"""Own tracks end to end: where laps live, laps bound to their track's gates, make_laps' lap
time and overwrite rules, and honest re-runs of datasets (settings recorded, reports exact)."""

import json
from pathlib import Path

import pytest
import yaml

from bulletrace.commands import cli
from bulletrace.flights.collect import CollectConfig, check_expert, collect, collected_rows
from bulletrace.flights.laps import select_laps
from bulletrace.sim.track import WORLDS_DIR, load_track
from bulletrace.trajectory import lap_dir, load_lap, read_manifest, regenerate

ROOT = Path(__file__).resolve().parent.parent

OWN_TRACK = """\
# a 6-gate oval with one smaller gate
name: oval6
gates:
  - {position: [-10.0, -6.0, 2.0], yaw_deg: 0}
  - {position: [6.0, -6.0, 2.5], yaw_deg: 0}
  - {position: [14.0, 2.0, 3.0], yaw_deg: 90}
  - {position: [4.0, 7.0, 2.5], yaw_deg: 180, size: 1.8}
  - {position: [-8.0, 6.0, 2.0], yaw_deg: 180}
  - {position: [-15.0, 0.0, 2.5], yaw_deg: -90}
arena: {x: [-20, 20], y: [-12, 12], z: [0, 7]}
start: {position: [-14.0, -6.0, 0.6], yaw_deg: 0}
"""


def _tool(name):
    from bulletrace.commands import load

    return load(name.replace("_", "-"))


def test_lap_dir_rule_is_next_to_the_track_file(tmp_path):
    assert lap_dir("flat") == WORLDS_DIR / "laps" / "flat"  # the shipped laps: unchanged
    assert lap_dir(WORLDS_DIR / "tight.yaml") == WORLDS_DIR / "laps" / "tight"
    assert lap_dir(tmp_path / "mine.yaml") == tmp_path / "laps" / "mine"  # the file's stem, not its name field
    assert lap_dir(tmp_path / "mine.yaml", tmp_path / "elsewhere") == tmp_path / "elsewhere"
    for name in ("flat", "tight"):  # the shipped manifests record their track's hash
        assert read_manifest(lap_dir(name))["track_sha256"] == load_track(name).content_sha256()


def test_track_hash_counts_gates_not_formatting(tmp_path):
    spec = yaml.safe_load((WORLDS_DIR / "flat.yaml").read_text())
    spec["name"] = "renamed"
    spec["start"]["position"] = [4.5, -4.0, 0.6]  # the start does not shape the laps
    for g in spec["gates"]:  # ints written as floats, flow style, no comments
        g["position"] = [float(v) for v in g["position"]]
    (tmp_path / "a.yaml").write_text(yaml.safe_dump(spec, default_flow_style=True))
    assert load_track(tmp_path / "a.yaml").content_sha256() == load_track("flat").content_sha256()
    spec["gates"][3]["size"] = 2.4
    (tmp_path / "b.yaml").write_text(yaml.safe_dump(spec))
    assert load_track(tmp_path / "b.yaml").content_sha256() != load_track("flat").content_sha256()


def test_laps_made_for_other_gates_are_refused(tmp_path):
    spec = yaml.safe_load((WORLDS_DIR / "flat.yaml").read_text())
    spec["gates"][2]["position"][0] = -24.0  # one gate moved by 1 m, same name, same file stem
    path = tmp_path / "flat.yaml"
    path.write_text(yaml.safe_dump(spec))
    shipped = WORLDS_DIR / "laps" / "flat"
    with pytest.raises(ValueError, match=r"manifest\.yaml: these laps were made for another track") as e:
        select_laps(str(path), ["test"], shipped)
    assert str(path) in str(e.value) and "worlds/flat.yaml" in str(e.value)
    with pytest.raises(ValueError, match="made for another track"):
        load_lap(shipped / "test_00.csv", load_track(path))
    with pytest.raises(FileNotFoundError, match=r"bulletrace make-laps --track"):  # the rule: tmp/laps/flat, none there
        select_laps(str(path))


@pytest.fixture(scope="module")
def own_laps(tmp_path_factory):
    d = tmp_path_factory.mktemp("own")
    track = d / "oval6.yaml"
    track.write_text(OWN_TRACK)
    report = regenerate(str(track), None, split_sizes={"train": 1, "test": 1}, lap_time=7.0)
    return track, report


def test_make_laps_own_track_at_the_asked_lap_time(own_laps):
    track, report = own_laps
    assert report.out_dir == track.parent / "laps" / "oval6" and report.all_feasible
    m = read_manifest(report.out_dir)
    assert m["track_sha256"] == load_track(track).content_sha256()
    assert m["lap_time_target"] == {"median_lap_time_s": 7.0}
    train = next(e for e in m["laps"] if e["split"] == "train")
    assert train["target_lap_time"] == 7.0 and abs(train["lap_time"] - 7.0) < 1e-9  # one lap: the median
    assert [e["file"] for e in select_laps(str(track))] == ["train_00.csv", "test_00.csv"]
    assert 4.0 < report.fastest_lap_time < 7.0 and 50 < report.line_length < 75
    assert "clear: closest approach of the drone centre" in report.table()


def test_make_laps_refuses_other_settings_and_bad_speeds(own_laps):
    track, report = own_laps
    before = (report.out_dir / "manifest.yaml").read_bytes()
    with pytest.raises(ValueError, match=r"other settings \(.*seed: 0 -> 1"):
        regenerate(str(track), seed=1, split_sizes={"train": 1, "test": 1}, lap_time=7.0)
    with pytest.raises(ValueError, match=r"lap_time_target: \{'median_lap_time_s': 7.0\} -> \{'mean_speed_m_s'"):
        regenerate(str(track), split_sizes={"train": 1, "test": 1}, speed=9.0)
    with pytest.raises(ValueError, match="--replan would re-optimise"):
        regenerate(str(track), split_sizes={"train": 1, "test": 1}, lap_time=7.0, replan=True)
    assert (report.out_dir / "manifest.yaml").read_bytes() == before
    out = track.parent / "fast"
    with pytest.raises(ValueError, match=r"--speed 40 m/s: faster than .* fastest feasible lap is \d+\.\d\d s"):
        regenerate(str(track), out, split_sizes={"train": 1, "test": 0}, speed=40.0)
    with pytest.raises(ValueError, match="give one of them"):
        regenerate(str(track), out, lap_time=7.0, speed=9.0)
    assert not (out / "manifest.yaml").exists()


def test_make_laps_plain_flat_does_not_touch_the_shipped_laps(capsys):
    before = (WORLDS_DIR / "laps" / "flat" / "manifest.yaml").read_bytes()
    mod = _tool("make_laps")
    assert cli.run(mod.main, mod.build_parser(), ["--track", "flat"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "holds the shipped reference laps" in err and "--out" in err
    assert (WORLDS_DIR / "laps" / "flat" / "manifest.yaml").read_bytes() == before


def _replay(**kw):
    return CollectConfig(**{"laps": ["train_00"], "mode": "replay", "camera": True, "width": 64, "height": 48,
                            "camera_hz": 2.0, **kw})


def test_collect_rerun_with_other_settings_names_the_field(tmp_path):
    assert len(collect(_replay(), tmp_path, progress=False)) == 1
    index = (tmp_path / "index.json").read_bytes()
    with pytest.raises(ValueError, match=r"holds episodes with other settings \(keep_frames: True -> False\)"):
        collect(_replay(keep_frames=False), tmp_path, progress=False)
    with pytest.raises(ValueError, match=r"camera_hz: 2.0 -> 3.0"):
        collect(_replay(camera_hz=3.0), tmp_path, progress=False)
    assert (tmp_path / "index.json").read_bytes() == index
    assert json.loads((tmp_path / "config.json").read_text())["keep_frames"] is True


def test_collect_noop_leaves_summary_unchanged(tmp_path, capsys):
    mod = _tool("collect")
    argv = ["--mode", "replay", "--laps", "train_00", "--width", "64", "--height", "48", "--camera-hz", "2",
            "--workers", "1", "--out", str(tmp_path)]
    assert cli.run(mod.main, mod.build_parser(), argv) == 0
    summary = (tmp_path / "summary.json").read_bytes()
    assert [r["episode"] for r in json.loads(summary)] == ["train_00_r00"]
    capsys.readouterr()
    assert cli.run(mod.main, mod.build_parser(), argv) == 0
    assert "nothing new: all 1 episodes asked for were on disk" in capsys.readouterr().out
    assert (tmp_path / "summary.json").read_bytes() == summary


def test_check_expert_report_covers_only_the_requested_laps(tmp_path):
    first = check_expert(tmp_path, reps=1, laps=["train_00", "train_01"], progress=False)
    assert (first["nominal_total"], first["perturbed_total"], first["new_flights"]) == (2, 2, 4)
    again = check_expert(tmp_path, reps=1, laps=["train_01"], progress=False)
    assert [r["episode"] for r in again["nominal_rows"]] == ["train_01_r00"]
    assert (again["nominal_total"], again["perturbed_total"], again["new_flights"]) == (1, 1, 0)
    assert collected_rows(CollectConfig(laps=["train_00"]), tmp_path / "nominal")[0]["episode"] == "train_00_r00"
    with pytest.raises(ValueError, match=r"perturbed: holds episodes with other settings \(perturb_pos: 0.2 -> 1.5"):
        check_expert(tmp_path, reps=1, perturb_pos=1.5, laps=["train_01"], progress=False)
