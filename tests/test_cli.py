"""Every tool refuses a user's mistake with one line naming the argument, exit 2, nothing written."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from helpers import tool as load_tool

from bulletrace.commands import cli

pytestmark = pytest.mark.unit  # make test-fast

ROOT = Path(__file__).resolve().parent.parent




# (tool, arguments, what the one line must say). OUT is replaced by a fresh folder that must not appear.
CASES = [
    ("collect", ["--workers", "0"], "--workers: expected an integer >= 1, got 0"),
    ("collect", ["--workers", "-3"], "--workers: expected an integer >= 1"),
    ("collect", ["--seed", "-1"], r"--seed: expected an integer in \[0, 2\*\*32\) \(a seed\)"),
    ("collect", ["--seed", "1e3"], "--seed: expected an integer"),
    ("collect", ["--perturb-vel", "inf"], "--perturb-vel: expected a finite number"),
    ("collect", ["--perturb-pos", "nan"], "--perturb-pos: expected a finite number"),
    ("collect", ["--perturb-pos", "-0.5"], r"--perturb-pos: expected a value in \[0, 10\] m, got -0.5"),
    ("collect", ["--perturb-pos", "50"], r"--perturb-pos: expected a value in \[0, 10\] m, got 50"),
    ("collect", ["--reps", "two"], "--reps: expected an integer, got 'two'"),
    ("collect", ["--camera-hz", "0"], r"--camera-hz: expected a rate in \(0, 100\] Hz"),
    ("collect", ["--camera-hz", "900"], r"--camera-hz: expected a rate in \(0, 100\] Hz, got 900"),
    ("collect", ["--width", "0"], r"--width: expected an image width in \[8, 2048\] px"),
    ("collect", ["--width", "1000000"], r"--width: expected an image width in \[8, 2048\] px, got 1000000"),
    ("collect", ["--reps", "100000000000000000000000"], r"--reps: expected an integer in \[1, 1000\]"),
    ("collect", ["--mode", "fly"], "--mode: invalid choice"),
    ("collect", ["--laps", "train_99"], r"unknown laps or splits for track 'flat': \['train_99'\]"),
    ("collect", ["--track", "nonexistent_track"], "nonexistent_track"),
    ("collect", ["--gaze"], "field 'camera': expected true when features, gaze or replay"),
    ("collect", ["--bogus"], "unrecognized arguments: --bogus"),
    ("collect", ["--state-source", "gps"], "--state-source: invalid choice: 'gps'"),
    ("collect", ["--mode", "replay", "--state-source", "estimate"], "field 'state_source'"),
    ("collect", ["--backend", "dask"], "--backend: invalid choice: 'dask'"),
    ("collect", ["--ray-address", "auto"], "--ray-address is only for --backend ray"),
    ("fly", ["--ckpt", "expert", "--state-source", "truth"], "--state-source: invalid choice"),
    ("check_expert", ["--reps", "0"], r"--reps: expected an integer in \[1, 1000\]"),
    ("check_expert", ["--perturb-vel", "-1"], r"--perturb-vel: expected a value in \[0, 10\] m/s"),
    ("check_expert", ["--laps", "nope"], "unknown laps or splits"),
    ("demo", ["--pilot", "human"], "--pilot: invalid choice"),
    ("demo", ["--camera-hz", "-15"], r"--camera-hz: expected a rate in \(0, 100\] Hz"),
    ("demo", ["--width", "wide"], "--width: expected an integer"),
    ("make_laps", ["--train", "-1"], r"--train: expected an integer in \[0, 1000\]"),
    ("make_laps", ["--train", "100000000"], r"--train: expected an integer in \[0, 1000\]"),
    ("make_laps", ["--lap-time", "0.01"], r"--lap-time 0.01 s: no lap of .*flat.yaml can take that long or short"),
    ("make_laps", ["--speed", "500"], r"--speed 500 m/s: expected a mean speed in \[2, 60\] m/s"),
    ("make_laps", ["--seed", "x"], "--seed: expected an integer"),
    ("make_laps", ["--lap-time", "0"], "--lap-time: expected a finite number > 0"),
    ("make_laps", ["--lap-time", "9", "--speed", "5"], "--speed: not allowed with argument --lap-time"),
    ("collect", ["--laps-dir", "/nonexistent_laps"], "no reference laps for track 'flat' in /nonexistent_laps"),
    ("check_expert", ["--track", "/nonexistent/bad.yaml", "--laps", "train_00"], "/nonexistent/bad.yaml"),
    ("train_attention", ["--epochs", "0"], "--epochs: expected an integer >= 1"),
    ("train_attention", ["--subset", "1.5"], r"--subset: expected a fraction in \(0, 1\]"),
    ("train_attention", ["--lr", "-1"], "--lr: expected a finite number > 0"),
    ("train_attention", ["--pretrained", "/nonexistent/resnet18.pth"], "no such file: '/nonexistent/resnet18.pth'"),
    ("train_attention", ["--device", "tpu"], "--device: invalid choice"),
    ("train_attention", ["--data", "/nonexistent/data"], "/nonexistent/data"),
    ("eval_attention", ["--ckpt", "/nonexistent/best.pt"], "no such file"),
    ("eval_attention", ["--stride", "0"], "--stride: expected an integer >= 1"),
    ("train_controller", [], "the following arguments are required: --branch"),
    ("train_controller", ["--branch", "lidar"], "--branch: invalid choice"),
    ("train_controller", ["--branch", "attention"], "field 'attention': expected the path of an attention checkpoint"),
    ("train_controller", ["--branch", "none", "--preset", "huge"], "--preset: invalid choice"),
    ("train_controller", ["--branch", "none", "--workers", "0"], "--workers: expected an integer >= 1"),
    ("train_controller", ["--branch", "none", "--epochs", "0"], "--epochs: expected an integer"),
    ("train_controller", ["--branch", "none", "--track", "nowhere"], "nowhere"),
    ("fly", [], "one of the arguments --ckpt --policy is required"),
    ("fly", ["--ckpt", "/nonexistent.pt"], "no such file"),
    ("fly", ["--ckpt", "expert", "--reps", "0"], r"--reps: expected an integer in \[1, 1000\]"),
    ("fly", ["--ckpt", "expert", "--laps", "test_42"], "unknown laps or splits"),
    ("fly", ["--ckpt", "expert", "--split", "val"], "--split: invalid choice"),
    ("bench", ["--only", "everything"], "--only: invalid choice"),
    # hostile or mistaken paths, names and addresses (the security and integrity issue)
    ("collect", ["--backend", "ray", "--ray-address", "notahost:99999"],
     r"--ray-address: 'notahost:99999': expected 'auto' or HOST:PORT with a port in 1\.\.65535"),
    ("demo", ["--lap", "../../flat"], r"--lap: --lap '\.\./\.\./flat': expected a plain name"),
    ("demo", ["--lap", "nope"], r"unknown laps or splits for track 'flat': \['nope'\]"),
    ("make_track", ["--name", "../../x"], r"--name: --name '\.\./\.\./x': expected a plain name"),
    ("reproduce", ["--from", "/nonexistent_models"], r"--from: no such folder: '/nonexistent_models'"),
    ("random_tracks", ["--n", "1000000000"], r"--n: expected an integer in \[1, 1000\]"),
    ("train_controller", ["--branch", "none", "--random-tracks", "1000000000"],
     r"--random-tracks: expected an integer in \[0, 1000\]"),
    ("generalisation", ["--ckpt", "expert", "--tracks", "5000"], r"--tracks: expected an integer in \[1, 1000\]"),
    ("teacher_probe", ["--data", "/etc/passwd"], "--data: /etc/passwd: exists and is not a folder"),
    ("teacher_probe", ["--data", "/tmp", "--student", "/nonexistent.pt"], "--student: no such file"),
]

OUT_OPTION = {"collect": "--out", "check_expert": "--out", "demo": "--out", "make_laps": "--out",
              "train_attention": "--out", "eval_attention": "--out", "train_controller": "--out", "fly": "--out",
              "bench": None, "make_track": None, "reproduce": "--out", "random_tracks": "--out",
              "generalisation": "--out", "teacher_probe": None}


@pytest.mark.parametrize("tool,args,message", CASES, ids=[f"{t}:{' '.join(a)}" for t, a, _ in CASES])
def test_user_mistake_gives_one_line(tool, args, message, tmp_path, capsys):
    import re

    mod = load_tool(tool)
    out = tmp_path / "out"
    argv = list(args) + ([OUT_OPTION[tool], str(out)] if OUT_OPTION[tool] else [])
    try:
        code = cli.run(mod.main, mod.build_parser(), argv)
    except SystemExit as e:  # argparse's own exit
        code = e.code
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert re.search(message, err), err
    assert not out.exists(), f"{tool} left {out} behind"


def test_debug_shows_the_traceback():
    res = subprocess.run([sys.executable, "-m", "bulletrace", "collect", "--laps", "nope", "--out",
                          "/tmp/bulletrace_never_written", "--debug"], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 2 and "Traceback" in res.stderr and "unknown laps" in res.stderr
    assert not Path("/tmp/bulletrace_never_written").exists()


@pytest.mark.parametrize("tool,args", [
    ("collect", []), ("fly", ["--ckpt", "expert"]), ("train_controller", ["--branch", "none"]), ("demo", []),
    ("make_laps", []), ("check_expert", []), ("generalisation", ["--ckpt", "expert"]), ("reproduce", []),
    ("train_attention", []), ("random_tracks", []), ("probe_features", []),
])
def test_out_that_is_a_file_or_empty_is_refused_before_any_work(tool, args, tmp_path, capsys):
    """An existing file as --out, or '' (which would write into the current folder), is refused
    when the options are parsed; the file is left as it was."""
    mod = load_tool(tool)
    existing = tmp_path / "results.txt"
    existing.write_text("keep me")
    for out, message in ((existing, "exists and is not a folder"), ("", "expected a folder path, got an empty string")):
        with pytest.raises(SystemExit) as e:
            cli.run(mod.main, mod.build_parser(), [*args, "--out", str(out)])
        err = capsys.readouterr().err.strip()
        assert e.value.code == 2 and len(err.splitlines()) == 1 and message in err, err
    assert existing.read_text() == "keep me"


def test_out_below_a_file_is_refused(tmp_path, capsys):
    (tmp_path / "f").write_text("")
    mod = load_tool("collect")
    with pytest.raises(SystemExit):
        cli.run(mod.main, mod.build_parser(), ["--out", str(tmp_path / "f" / "x")])
    assert "f is not a folder (expected an output folder)" in capsys.readouterr().err


def test_out_in_an_unwritable_folder_is_refused(tmp_path, capsys):
    import os

    if os.geteuid() == 0:
        pytest.skip("root may write anywhere")
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    mod = load_tool("collect")
    with pytest.raises(SystemExit):
        cli.run(mod.main, mod.build_parser(), ["--out", str(locked / "x")])
    assert "is not writable" in capsys.readouterr().err


def test_make_track_does_not_overwrite_a_track_without_force(tmp_path, capsys):
    mod = load_tool("make_track")
    out = tmp_path / "mine.yaml"
    out.write_text("name: mine\n")
    code = cli.run(mod.main, mod.build_parser(), ["--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "exists; pass --force to overwrite it" in err and out.read_text() == "name: mine\n"
    with pytest.raises(SystemExit):  # a folder as the track file
        cli.run(mod.main, mod.build_parser(), ["--out", str(tmp_path)])
    assert "is a folder (expected an output file)" in capsys.readouterr().err


def test_report_refuses_unknown_branches_empty_studies_and_foreign_folders(tmp_path, capsys):
    mod = load_tool("report")
    study = ROOT / "docs" / "study"
    cases = [(["--study", str(study), "--branches", "bogus"], "--branches bogus: not in"),
             (["--study", str(tmp_path)], "holds no study results"),
             (["--study", str(tmp_path / "nope")], "--study: no such folder"),
             (["--study", str(study), "--export", str(study)], "is the study folder itself"),
             (["--study", str(study)], "pass --force to do so, or --export FOLDER"),
             (["--study", str(study), "--export", "/proc/x"], "on the kernel's proc file system")]
    keep = tmp_path / "kept"
    keep.mkdir()
    (keep / "notes.md").write_text("mine")
    cases.append((["--study", str(study), "--export", str(keep)], "exists and is not empty"))
    for argv, message in cases:
        try:
            code = cli.run(mod.main, mod.build_parser(), argv)
        except SystemExit as e:
            code = e.code
        err = capsys.readouterr().err.strip()
        assert code == 2 and len(err.splitlines()) == 1 and message in err, (argv, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept"] and (keep / "notes.md").read_text() == "mine"


def test_an_error_starts_on_its_own_line_after_a_progress_bar(capsys):
    """A bar left open by the failing work is closed first: the error is a line of its own."""
    from tqdm import tqdm

    from bulletrace.commands import cli

    def main(args):
        bar = tqdm(total=3, desc="work")
        bar.update(1)
        raise ValueError("bad thing")

    assert cli.run(main, cli.parser("x", prog="tool"), []) == 2
    lines = capsys.readouterr().err.splitlines()
    assert lines[-1] == "tool: error: bad thing  (--debug for the traceback)"


def test_random_tracks_takes_the_backend_options_and_a_shipped_name():
    """random_tracks.py has --backend/--workers like the other flying tools, and --ckpt a shipped name."""
    mod = load_tool("random_tracks")
    args = mod.build_parser().parse_args(["--backend", "ray", "--workers", "2", "--ckpt", "oracle"])
    assert args.backend == "ray" and args.workers == 2 and args.ckpt.endswith("oracle.pt")


def test_estimator_check_takes_lap_names_like_fly(tmp_path):
    """estimator_check.py --laps takes lap names of --track (and still CSV paths); an unknown name is one line."""
    from bulletrace.commands import cli

    mod = load_tool("estimator_check")
    out = tmp_path / "r.json"
    assert cli.run(mod.main, mod.build_parser(), ["--laps", "nope", "--out", str(out)]) == 2
    import bulletrace.commands.estimator_check as cmd

    files = cmd._lap_files(["test_00", "train"], "flat", None)
    assert len(files) == 19 and any(f.endswith("test_00.csv") for f in files) and all(f.endswith(".csv") for f in files)


def test_train_controller_epochs_and_samples_replace_the_presets_schedule():
    """--epochs sets every round's epochs (also with --rounds), --samples-per-epoch the cap; neither: the preset's."""
    import bulletrace.commands.train_controller as mod
    from bulletrace.learning.dagger_config import preset_config

    parse = mod.build_parser().parse_args
    assert mod._schedule_overrides(parse(["--branch", "none"])) == {}
    cfg = preset_config("cpu", "tracks", **mod._schedule_overrides(
        parse(["--branch", "tracks", "--epochs", "5", "--samples-per-epoch", "3000"])))
    assert cfg.epochs == [5] * 5 and cfg.max_samples_per_epoch == 3000 and cfg.rollouts == [30] * 5
    cfg = preset_config("cpu", "none", **mod._schedule_overrides(parse(["--branch", "none", "--rounds", "2",
                                                                        "--epochs", "3"])))
    assert cfg.epochs == [3, 3] and cfg.rollouts == [30, 30] and cfg.max_samples_per_epoch == 12000


def test_train_controller_attention_runtime_given_replaces_the_presets():
    """--attention-runtime given (auto included) replaces the preset's (cpu-fast: onnxruntime-int8);
    none given keeps it; given for another branch it is refused."""
    import bulletrace.commands.train_controller as mod
    from bulletrace.learning.dagger_config import preset_config

    parse = mod.build_parser().parse_args
    args = ["--branch", "attention", "--attention", "models/attention_net.pt", "--preset", "cpu-fast"]

    def runtime(extra: list[str]) -> str:
        a = parse(args + extra)
        return preset_config(a.preset, a.branch, attention="a.pt", net=mod._net_overrides(a)).net.attention_runtime

    assert runtime([]) == "onnxruntime-int8"
    assert runtime(["--attention-runtime", "auto"]) == "auto"
    with pytest.raises(ValueError, match="--attention-runtime: only for --branch attention"):
        mod._net_overrides(parse(["--branch", "tracks", "--attention-runtime", "auto"]))
