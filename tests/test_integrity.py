"""Nothing damaged is used silently: checkpoints, episode files, laps, manifests, settings and
hostile YAML or special files are each refused with one line naming the file (and the field or
row), and the good controls beside them still load (so the checks cannot pass vacuously)."""

from __future__ import annotations

import json
import os
import re
import shutil
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
import yaml

from bulletrace.config import ConfigError, load_yaml
from bulletrace.control.controller import (
    CheckpointError,
    controller_sha256,
    read_controller_checkpoint,
    save_controller,
)
from bulletrace.dataset import CorruptEpisodeError, EpisodeDataset, read_episode, write_episode
from bulletrace.files import content_sha256
from bulletrace.sim.track import WORLDS_DIR, load_track
from bulletrace.tables import record_settings
from bulletrace.trajectory import load_lap, read_manifest
from bulletrace.types import Episode
from bulletrace.vision.attention.net import CheckpointError as AttentionCheckpointError
from bulletrace.vision.attention.net import load_checkpoint

pytestmark = pytest.mark.unit  # make test-fast

MODELS = Path(__file__).resolve().parent.parent / "models"
LAPS = WORLDS_DIR / "laps" / "flat"


def flip_bytes(path: Path, n: int = 5) -> None:
    """Invert ``n`` bytes spread over the middle half of the file (weights, for a checkpoint)."""
    data = bytearray(path.read_bytes())
    for k in range(n):
        i = len(data) // 4 + k * (len(data) // (2 * n))
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))


# ================================================================== checkpoints

@pytest.mark.parametrize("name", ["oracle", "attention", "tracks", "image", "none", "oracle_mixed"])
def test_shipped_controllers_carry_a_valid_checksum(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a format-1 (unchecked) file would warn
        ck = read_controller_checkpoint(MODELS / f"{name}.pt")
    assert ck["format_version"] == 2 and ck["sha256"] == controller_sha256(ck)


@pytest.mark.parametrize("name,load,error,why", [
    ("oracle.pt", read_controller_checkpoint, CheckpointError, r": (damaged file|not a readable)"),
    ("attention_net.pt", load_checkpoint, AttentionCheckpointError, r": expected .*(damaged|cannot)"),
])
def test_flipped_bytes_in_a_checkpoint_are_refused_naming_the_file(tmp_path, name, load, error, why):
    bad = tmp_path / name
    shutil.copyfile(MODELS / name, bad)
    flip_bytes(bad)
    with pytest.raises(error, match=re.escape(str(bad)) + why):
        load(bad)


def test_a_changed_weight_with_intact_container_is_refused(tmp_path):
    ck = torch.load(MODELS / "oracle.pt", weights_only=True)
    name = next(iter(ck["state_dict"]))
    ck["state_dict"][name] = ck["state_dict"][name].clone() + 375.0  # the weight the audit found changed
    torch.save(ck, tmp_path / "edited.pt")  # keeps the stored sha256
    with pytest.raises(CheckpointError, match=r"edited\.pt: damaged file: the checkpoint's content does not match"):
        read_controller_checkpoint(tmp_path / "edited.pt")


def test_non_finite_weights_are_refused_at_load_naming_the_checkpoint(tmp_path):
    ck = torch.load(MODELS / "oracle.pt", weights_only=True)
    name = next(k for k, v in ck["state_dict"].items() if v.is_floating_point())
    ck["state_dict"][name] = ck["state_dict"][name].clone().fill_(float("nan"))
    save_controller(tmp_path / "nan.pt", ck)  # a consistent checksum: only the values are wrong
    with pytest.raises(CheckpointError, match=r"nan\.pt: non-finite weights \(NaN or inf\) in " + re.escape(name)):
        read_controller_checkpoint(tmp_path / "nan.pt")


def test_a_format_1_checkpoint_is_refused_and_trusted_only_through_a_signed_copy(tmp_path, monkeypatch, capsys):
    """Relabelled format 1, checksum removed, weights x1000: refused; --trust-unsigned flies a signed copy."""
    from bulletrace.commands import cli

    ck = torch.load(MODELS / "oracle.pt", weights_only=True)
    ck.pop("sha256")
    ck["format_version"] = 1
    name = next(k for k, v in ck["state_dict"].items() if v.is_floating_point())
    ck["state_dict"][name] = ck["state_dict"][name] * 1000
    torch.save(ck, tmp_path / "old.pt")
    with pytest.raises(CheckpointError, match=r"old\.pt: a format-1 controller checkpoint carries no checksum.*"
                                              r"--trust-unsigned"):
        read_controller_checkpoint(tmp_path / "old.pt")
    monkeypatch.setenv("BULLETRACE_CACHE", str(tmp_path / "cache"))
    signed = cli.signed_copy(str(tmp_path / "old.pt"))
    assert signed != str(tmp_path / "old.pt") and "carries no checksum" in capsys.readouterr().err
    back = read_controller_checkpoint(signed)  # the user's weights, now under a checksum
    assert torch.equal(back["state_dict"][name], ck["state_dict"][name]) and back["format_version"] == 2
    assert cli.signed_copy(str(MODELS / "oracle.pt")) == str(MODELS / "oracle.pt")  # a signed one is used as it is


def test_a_damaged_checkpoint_is_one_line_in_fly(tmp_path, capsys):
    from helpers import tool

    from bulletrace.commands import cli

    bad = tmp_path / "oracle.pt"
    shutil.copyfile(MODELS / "oracle.pt", bad)
    flip_bytes(bad)
    mod = tool("fly")
    code = cli.run(mod.main, mod.build_parser(), ["--ckpt", str(bad), "--laps", "test_00", "--reps", "1",
                                                   "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and str(bad) in err, err
    assert not (tmp_path / "out").exists()


# ================================================================== episode files

def episode(n: int = 40) -> Episode:
    rng = np.random.default_rng(1)
    return Episode(t=np.arange(n) * 0.02, state=rng.normal(size=(n, 13)), reference=rng.normal(size=(n, 13)),
                   command=rng.normal(size=(n, 4)), expert_command=rng.normal(size=(n, 4)),
                   policy_command=rng.normal(size=(n, 4)), expert_acting=rng.random(n) > 0.5,
                   frame_t=np.arange(3) / 15, frames=rng.integers(0, 255, (3, 12, 16, 3), dtype=np.uint8),
                   events={"gate_times": [0.1], "collision": None}, meta={"track": "flat"})


def rewrite(path: Path, name: str, value, keep_checksum: bool = False) -> None:
    """Replace dataset ``name`` of an episode file; its checksum is updated unless ``keep_checksum``."""
    with h5py.File(path, "r+") as f:
        old = f[name].attrs.get("sha256")
        del f[name]
        f.create_dataset(name, data=value)
        f[name].attrs["sha256"] = old if keep_checksum else content_sha256(np.asarray(value))


def test_flipped_data_in_an_episode_is_refused_and_flown_again(tmp_path):
    ds = EpisodeDataset(tmp_path)
    ds.add("a", episode(), {"lap": "x"})
    ds.add("b", episode(), {"lap": "y"})
    with h5py.File(tmp_path / "a.h5", "r+") as f:
        f["state"][3, 0] += 1e-9  # the bytes of one value changed, the file still parses
    with pytest.raises(CorruptEpisodeError, match=r"a\.h5: .*/state: its content does not match its sha256"):
        read_episode(tmp_path / "a.h5")
    with pytest.warns(RuntimeWarning, match=r"1 corrupt episode file\(s\) dropped from the index"):
        again = EpisodeDataset(tmp_path)  # a resumed collection
    assert again.names() == ["b"] and not again.has("a")


@pytest.mark.parametrize("case,why", [
    ("shape", r"state has shape \(5,\), expected \(40, 13\)"),
    ("nan", r"state holds NaN or inf \(rows \[7\]\)"),
    ("frames", r"frames have shape"),
])
def test_consistent_but_malformed_arrays_are_refused(tmp_path, case, why):
    path = write_episode(tmp_path / "e.h5", episode())
    if case == "shape":
        rewrite(path, "state", np.zeros(5))
    elif case == "nan":
        s = episode().state.copy()
        s[7] = np.nan
        rewrite(path, "state", s)
    else:
        rewrite(path, "frames", np.zeros((2, 12, 16, 3), np.uint8))
    with pytest.raises(CorruptEpisodeError, match=re.escape(str(path)) + ".*" + why):
        read_episode(path)


@pytest.mark.parametrize("attr", ["events", "meta"])
def test_invalid_json_attributes_are_refused(tmp_path, attr):
    path = write_episode(tmp_path / "e.h5", episode())
    with h5py.File(path, "r+") as f:
        f.attrs[attr] = "{not json"
    with pytest.raises(CorruptEpisodeError, match="do not match attrs_sha256"):
        read_episode(path)
    with h5py.File(path, "r+") as f:  # also when the checksum was forged to match
        from bulletrace.dataset import _attrs_sha256

        f.attrs["attrs_sha256"] = _attrs_sha256({k: str(f.attrs.get(k, "")) for k in ("events", "meta", "summary")})
    with pytest.raises(CorruptEpisodeError, match=f"attribute '{attr}' is not valid JSON"):
        read_episode(path)


def test_a_format_2_episode_without_checksums_still_reads(tmp_path):
    path = write_episode(tmp_path / "e.h5", episode())
    with h5py.File(path, "r+") as f:
        f.attrs["format_version"] = 2
        for name in list(f):
            if isinstance(f[name], h5py.Dataset):
                del f[name].attrs["sha256"]
        f["state"][0, 0] = 42.0  # not detectable without a checksum: the shape and value checks still run
    ep, _ = read_episode(path)
    assert ep.state[0, 0] == 42.0


def test_index_and_settings_of_the_wrong_type(tmp_path):
    ds = EpisodeDataset(tmp_path)
    ds.add("a", episode(), {"lap": "x"})
    (tmp_path / "index.json").write_text("[1, 2]")
    with pytest.warns(RuntimeWarning, match=r"index\.json: top level is a list, expected a dict"):
        again = EpisodeDataset(tmp_path)
    assert again.names() == ["a"]  # rebuilt from the files
    (tmp_path / "config.json").write_text('"a string"')
    with pytest.raises(ValueError, match=r"config\.json: top level is a str, expected a dict"):
        record_settings(tmp_path / "config.json", {"seed": 0}, "episodes")
    (tmp_path / "config.json").write_text("{truncated")
    with pytest.raises(ValueError, match=r"config\.json: not valid JSON"):
        record_settings(tmp_path / "config.json", {"seed": 0}, "episodes")


# ================================================================== laps and manifests

@pytest.fixture
def laps(tmp_path) -> Path:
    d = tmp_path / "laps"
    shutil.copytree(LAPS, d)
    return d


def resign(path: Path) -> None:
    """Record a lap CSV's new SHA-256 in its manifest: the value checks below are the ones a lap
    set made wrongly (not changed afterwards) meets; a changed file fails its checksum first
    (tests/test_input_guards.py).
    """
    import hashlib

    manifest = path.parent / "manifest.yaml"
    text = manifest.read_text()
    start = text.index("  sha256: ", text.index(f"- file: {path.name}"))
    end = text.index("\n", start)
    manifest.write_text(text[:start] + f"  sha256: {hashlib.sha256(path.read_bytes()).hexdigest()}" + text[end:])


def edit_csv(path: Path, row: int, column: str, value: str) -> None:
    lines = path.read_text().splitlines()
    cols = lines[0].split(",")
    cells = lines[row].split(",")
    cells[cols.index(column)] = value
    lines[row] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    resign(path)


@pytest.mark.parametrize("column,value,why", [
    ("px", "nan", r"row 11 column px: nan, expected a finite number"),
    ("vy", "inf", r"row 11 column vy: inf, expected a finite number"),
    ("pz", "1e308", r"row 11 column pz: 1e\+308, expected a position \(m\) within ±10000"),
    ("px", "100.5", r"rows 1[01]-1[12]: the position jumps"),
    ("qw", "5", r"row 11: quaternion norm .*, expected a unit quaternion"),
    ("t", "0.05", r"row 11 column t: 0\.05, expected times from >= 0 that increase"),
])
def test_damaged_lap_values_are_refused_naming_file_and_row(laps, column, value, why):
    path = laps / "test_00.csv"
    edit_csv(path, 10, column, value)
    with pytest.raises(ValueError, match=re.escape(str(path)) + ": " + why):
        load_lap(path, load_track("flat"))


def test_a_cut_or_header_only_lap_is_refused(laps):
    path = laps / "test_00.csv"
    text = path.read_text().splitlines()
    path.write_text("\n".join(text[:11]) + "\n")  # the header and 10 rows
    resign(path)
    with pytest.raises(ValueError, match=r"test_00\.csv: 10 rows ending at t = 0\.09 s, expected the manifest's lap"):
        load_lap(path, load_track("flat"))
    path.write_text(text[0] + "\n")
    resign(path)
    with pytest.raises(ValueError, match=r"test_00\.csv: 0 data rows, expected a lap"):
        load_lap(path)


def test_a_lap_outside_the_arena_is_refused(laps):
    path = laps / "test_00.csv"
    lines = path.read_text().splitlines()
    cols = lines[0].split(",")
    rows = [ln.split(",") for ln in lines[1:]]
    for r in rows:
        r[cols.index("pz")] = f"{float(r[cols.index('pz')]) + 8:.9g}"  # the whole lap 8 m higher: above the arena
    path.write_text("\n".join([lines[0]] + [",".join(r) for r in rows]) + "\n")
    resign(path)
    with pytest.raises(ValueError, match=r"lies outside the arena"):
        load_lap(path, load_track("flat"))


def manifest_with(laps: Path, edit) -> Path:
    path = laps / "manifest.yaml"
    data = yaml.safe_load(path.read_text())
    data = edit(data)
    path.write_text(yaml.safe_dump(data, sort_keys=False) if not isinstance(data, str) else data)
    return path


@pytest.mark.parametrize("edit,field,expected", [
    (lambda d: {**d, "laps": d["laps"] + [d["laps"][0]]}, r"laps\[36\]\.file", "each lap listed once"),
    (lambda d: {**d, "rate_hz": 0}, "rate_hz", r"a sample rate in \(0, 10000\] Hz"),
    (lambda d: {**d, "rate_hz": float("nan")}, "rate_hz", "a sample rate"),
    (lambda d: {k: v for k, v in d.items() if k != "laps"}, "laps", "a non-empty list of lap entries"),
    (lambda d: {**d, "track_sha256": "0" * 64}, "track_sha256", "64 hex digits .*not all zero"),
    (lambda d: {**d, "laps": [{**d["laps"][0], "file": "../../flat.yaml"}]}, r"laps\[0\]\.file", "a plain file name"),
    (lambda d: {**d, "laps": [{**d["laps"][0], "duration": -1}]}, r"laps\[0\]\.duration", r"a time in \(0, 3600\]"),
    (lambda d: [d], "<top level>", "a mapping"),
    (lambda d: "", "<top level>", "a mapping"),
])
def test_bad_manifests_are_one_line_naming_file_and_field(laps, edit, field, expected):
    path = manifest_with(laps, edit)
    with pytest.raises(ConfigError, match=re.escape(str(path)) + f": field '{field}': expected {expected}"):
        read_manifest(path)


def test_good_laps_and_manifests_still_load(laps):
    assert len(read_manifest(laps)["laps"]) == 36
    lap = load_lap(laps / "test_00.csv", load_track("flat"))
    assert len(lap.gate_times) == 10


# ================================================================== hostile YAML and special files

def bomb(levels: int) -> str:
    lines = ["a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    return "\n".join(lines)


def test_an_alias_bomb_inside_a_field_is_refused_at_once(tmp_path):
    text = (WORLDS_DIR / "flat.yaml").read_text()
    body = "\n".join("  " + ln for ln in bomb(9).splitlines())
    path = tmp_path / "bomb.yaml"
    path.write_text(f"name:\n{body}\n" + "\n".join(ln for ln in text.splitlines() if not ln.startswith("name:")))
    assert path.stat().st_size < 4000
    with pytest.raises(ConfigError, match=r"bomb\.yaml: field '<file>': expected a YAML document of sane size "
                                          r"\(the document expands to more than 200000 nodes"):
        load_track(path)


def test_a_moderate_expansion_gives_a_short_message(tmp_path):
    """7 levels (4.8 M nodes) are refused too; a smaller one (5 levels, 59 k) is a type error whose
    message is cut rather than repeating the expanded value."""
    path = tmp_path / "t.yaml"
    path.write_text("name:\n" + "\n".join("  " + ln for ln in bomb(5).splitlines()) + "\n"
                    + "\n".join(ln for ln in (WORLDS_DIR / "flat.yaml").read_text().splitlines()
                                if not ln.startswith("name:")))
    with pytest.raises(ConfigError) as e:
        load_track(path)
    assert "field 'name': expected a string" in str(e.value) and len(str(e.value)) < 400


def test_a_recursive_alias_is_refused(tmp_path):
    path = tmp_path / "r.yaml"
    path.write_text("a: &a [1, *a]\n")
    with pytest.raises(ConfigError, match="refers to a node that contains it"):
        load_yaml(path)


def test_fifo_device_and_folder_are_refused_without_blocking(tmp_path):
    fifo = tmp_path / "track.yaml"
    os.mkfifo(fifo)  # reading it would block forever
    with pytest.raises(ConfigError, match=r"track\.yaml: field '<file>': .*is a FIFO, not a regular file"):
        load_track(fifo)
    with pytest.raises(ConfigError, match=r"/dev/zero: field '<file>': .*is a device, not a regular file"):
        load_track("/dev/zero")
    with pytest.raises(ConfigError, match="is a directory"):
        load_yaml(tmp_path)
    with pytest.raises(CheckpointError, match="is a FIFO"):
        read_controller_checkpoint(fifo)


def test_an_oversized_yaml_is_refused_before_parsing(tmp_path, monkeypatch):
    path = tmp_path / "big.yaml"
    path.write_text("name: x\n" + "#" * 5000 + "\n")
    import bulletrace.config as config

    monkeypatch.setattr(config, "MAX_YAML_BYTES", 1000)
    with pytest.raises(ConfigError, match=r"big\.yaml: .*5009 bytes, more than the 1000 allowed"):
        load_yaml(path)


def test_shipped_tracks_still_load():
    assert load_track("flat").n_gates == 10 and load_track("tight").n_gates > 0
    assert json.loads(json.dumps(load_yaml(WORLDS_DIR / "flat.yaml")))["name"] == "flat"
