"""Bad input refused before any work, in one line: outputs that cannot be made, oversized YAML,
changed lap files, edited indexes, folders of unknown settings, lines that cannot be flown."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from bulletrace.config import MAX_YAML_BYTES, MAX_YAML_NODES, ConfigError, load_yaml
from bulletrace.files import check_output_path, holds_json, refresh_text
from bulletrace.tables import record_settings

pytestmark = pytest.mark.unit
ROOT = Path(__file__).resolve().parent.parent


def test_outputs_through_a_link_loop_or_too_long_a_name_or_on_the_kernels_file_systems_are_refused(tmp_path):
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    for kind in ("folder", "file"):
        with pytest.raises(ValueError, match="runs through a loop of symbolic links"):
            check_output_path(str(tmp_path / "a" / "x"), kind)
        with pytest.raises(ValueError, match="300 bytes, more than the 255 the file system allows"):
            check_output_path(str(tmp_path / ("x" * 300) / "y"), kind)
        with pytest.raises(ValueError, match="the kernel's proc file system"):
            check_output_path("/proc/x/y", kind)
        with pytest.raises(ValueError, match="the kernel's sysfs file system"):
            check_output_path("/sys/x", kind)
    long_path = str(tmp_path / "/".join(["y" * 200] * 25))
    with pytest.raises(ValueError, match="longer than the"):
        check_output_path(long_path, "folder")
    assert check_output_path(str(tmp_path / "new" / "deeper"), "folder") == tmp_path / "new" / "deeper"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b"]  # nothing made by the check


def test_a_closed_pipe_ends_the_command_quietly():
    code = ("import os, sys\nr, w = os.pipe()\nos.close(r)\nos.dup2(w, 1)\n"
            "from bulletrace.commands import main\nsys.exit(main(['--help']))\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 141 and "Traceback" not in run.stderr and run.stderr == "", run.stderr


def test_yaml_is_refused_by_size_before_parsing_and_by_node_count_while_reading(tmp_path, monkeypatch):
    import bulletrace.config as config

    big = tmp_path / "big.yaml"
    big.write_text("gates:\n" + "  - [1, 2, 3]\n" * (MAX_YAML_BYTES // 13 + 10))
    composed = []
    real = config.UniqueKeyLoader.compose_node
    monkeypatch.setattr(config.UniqueKeyLoader, "compose_node",
                        lambda self, *a: composed.append(1) or real(self, *a))
    with pytest.raises(ConfigError, match=f"more than the {MAX_YAML_BYTES} allowed for a YAML file"):
        load_yaml(big)
    assert composed == []  # refused from its size alone, before a node is built (parsing it took 120 s)
    many = tmp_path / "many.yaml"
    many.write_text("gates: [" + "1," * (MAX_YAML_NODES + 10) + "1]\n")
    with pytest.raises(ConfigError, match=f"more than {MAX_YAML_NODES} nodes") as e:
        load_yaml(many)
    assert "alias bomb" not in str(e.value)  # it has no alias: said as what it is
    assert MAX_YAML_NODES < len(composed) <= MAX_YAML_NODES + 2  # stopped while reading, not after


def test_a_yaml_syntax_error_is_one_line_with_its_position(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\ngates:\n  - {x: 1\n  - y: 2\n")
    with pytest.raises(ConfigError) as e:
        load_yaml(bad)
    msg = str(e.value)
    assert "\n" not in msg and "line 4 column 6" in msg and "^" not in msg and str(bad) in msg, msg


def test_a_changed_lap_file_is_refused_by_its_manifests_checksum(tmp_path):
    from bulletrace.config import ConfigError
    from bulletrace.sim.track import load_track
    from bulletrace.trajectory import lap_dir, load_lap

    laps = tmp_path / "laps"
    shutil.copytree(lap_dir("flat"), laps)
    track = load_track("flat")
    assert load_lap(laps / "test_00.csv", track).lap_time > 10  # as shipped: reads
    lines = (laps / "test_00.csv").read_text().split("\n")
    row = lines[5].split(",")
    row[1] = repr(float(row[1]) + 1e-4)  # one value by 0.1 mm: still a valid, continuous lap
    lines[5] = ",".join(row)
    (laps / "test_00.csv").write_text("\n".join(lines))
    with pytest.raises(ValueError, match=r"test_00\.csv: its content is not what .*manifest\.yaml records"):
        load_lap(laps / "test_00.csv", track)
    manifest = (laps / "manifest.yaml").read_text()
    start = manifest.index("  sha256: ", manifest.index("- file: test_00.csv"))
    end = manifest.index("\n", start)
    (laps / "manifest.yaml").write_text(manifest[:start] + manifest[end + 1:])  # the entry's checksum removed
    with pytest.raises(ConfigError, match=r"laps\[18\]\.sha256.*SHA-256 of the lap's CSV"):
        load_lap(laps / "test_00.csv", track)


def test_an_edited_index_entry_is_taken_from_its_file(tmp_path):
    from test_dataset import fake_episode

    from bulletrace.dataset import EpisodeDataset

    ds = EpisodeDataset(tmp_path)
    ds.add("a", fake_episode(seed=1), {"gates": 10, "success": True})
    text = (tmp_path / "index.json").read_text().replace('"success": true', '"extra": 1')
    (tmp_path / "index.json").write_text(text)
    with pytest.warns(RuntimeWarning, match=r"1 entry without a file or unlike its file's summary.*: a"):
        again = EpisodeDataset(tmp_path)
    assert again.index["a"] == {"gates": 10, "success": True}
    assert '"success": true' in (tmp_path / "index.json").read_text()  # and written back


def test_an_episode_written_onto_a_folder_leaves_nothing_behind(tmp_path):
    from test_dataset import fake_episode

    from bulletrace.dataset import write_episode

    (tmp_path / "x.h5").mkdir()
    with pytest.raises(IsADirectoryError, match=r"x\.h5: is a folder"):
        write_episode(tmp_path / "x.h5", fake_episode())
    assert [p.name for p in tmp_path.iterdir()] == ["x.h5"] and not any((tmp_path / "x.h5").iterdir())


def test_results_without_their_settings_file_are_not_resumed(tmp_path):
    (tmp_path / "index.json").write_text("{}")
    (tmp_path / "a.h5").write_bytes(b"")
    with pytest.raises(ValueError, match=r"holds results \(a\.h5, index\.json\) but no config\.json"):
        record_settings(tmp_path / "config.json", {"seed": 1}, "episodes")
    assert not (tmp_path / "config.json").exists()
    fresh = tmp_path / "fresh"
    record_settings(fresh / "config.json", {"seed": 1}, "episodes")  # an empty folder starts one
    record_settings(fresh / "config.json", {"seed": 1}, "episodes")  # and the same settings resume it
    with pytest.raises(ValueError, match="other settings"):
        record_settings(fresh / "config.json", {"seed": 2}, "episodes")


def test_a_damaged_derived_file_is_written_again(tmp_path):
    f = tmp_path / "summary.json"
    f.write_text("{{{")
    assert not holds_json(f) and refresh_text(f, '{"a": 1}') and f.read_text() == '{"a": 1}'
    assert not refresh_text(f, '{"a": 1}') and holds_json(f)  # left alone when it holds the table


def test_an_unflyable_line_names_the_limit_and_the_gate(tmp_path):
    from bulletrace.sim.track import load_track
    from bulletrace.trajectory.racing_line import InfeasibleLapError, nominal_plan

    (tmp_path / "box4.yaml").write_text(
        "name: box4\ngates:\n  - {position: [5.0, 0.0, 2.0], yaw_deg: 90}\n  - {position: [0.0, 5.0, 2.0], "
        "yaw_deg: 180}\n  - {position: [-5.0, 0.0, 2.0], yaw_deg: -90}\n  - {position: [0.0, -5.0, 2.0], yaw_deg: 0}"
        "\narena: {x: [-15, 15], y: [-15, 15], z: [0, 8]}\nstart: {position: [3.0, -4.0, 0.6], yaw_deg: 45}\n")
    box = load_track(tmp_path / "box4.yaml")
    with pytest.raises(InfeasibleLapError) as e:
        nominal_plan(box)
    msg = str(e.value)
    assert isinstance(e.value, ValueError)  # a user's track: one line, exit 2
    assert "min_horizontal_speed" in msg and "gate 0" in msg, msg


def test_path_error_measures_the_distance_to_the_path_not_the_clock():
    from bulletrace.evaluation.versus import path_error
    from bulletrace.sim.track import load_track
    from bulletrace.trajectory import lap_dir, load_lap

    ref = load_lap(lap_dir("flat") / "test_00.csv", load_track("flat"))
    p = ref.sample(ref.sample_times(50.0)).p
    late = p[: len(p) // 2]  # on the path, far behind the clock
    assert path_error(late, ref) < 0.02
    assert abs(path_error(late + np.array([0.0, 0.0, 0.3]), ref) - 0.3) < 0.03


def test_help_says_each_default_once():
    from bulletrace.commands import load

    ap = load("fly").build_parser()
    ap.prog = "bulletrace fly"
    text = " ".join(ap.format_help().split())
    assert "(default: None)" not in text and text.count("default runs/fly/") == 1
    assert "400x300" not in text and "the camera the controller was trained with" in text


def test_an_attention_checkpoint_without_a_checksum_is_refused(tmp_path):
    from bulletrace.vision.attention.net import CheckpointError, load_checkpoint

    ck = torch.load(ROOT / "models" / "attention_net.pt", weights_only=True)
    ck.pop("sha256")
    torch.save(ck, tmp_path / "old.pt")
    with pytest.raises(CheckpointError, match="carries no checksum.*--trust-unsigned"):
        load_checkpoint(tmp_path / "old.pt")
    assert os.path.getsize(tmp_path / "old.pt") > 0


def test_a_laps_folder_through_a_link_loop_is_said_as_such(tmp_path):
    from bulletrace.flights.laps import select_laps

    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    with pytest.raises(ValueError, match="cannot hold the laps of track 'flat': it runs through a loop"):
        select_laps("flat", ["test"], tmp_path / "a")


def test_a_warning_in_a_command_is_one_line_naming_it(tmp_path, capsys):
    import warnings

    from bulletrace.commands import cli

    ap = cli.parser("doc", prog="bulletrace demo")
    code = cli.run(lambda args: warnings.warn("the index was rebuilt", RuntimeWarning, stacklevel=2), ap, [])
    err = capsys.readouterr().err
    assert code == 0 and err == "bulletrace demo: warning: the index was rebuilt\n"
