"""A wheel built from the project carries the tracks, URDFs and laps, and works outside the checkout."""

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_wheel_has_the_worlds_and_loads_a_track_outside_the_checkout(tmp_path):
    import shutil

    # Built from a copy: setuptools builds in the source folder (build/, *.egg-info).
    src = tmp_path / "src"
    shutil.copytree(ROOT / "bulletrace", src / "bulletrace", ignore=shutil.ignore_patterns("__pycache__"))
    for f in ("setup.cfg", "pyproject.toml", "README.md"):
        shutil.copyfile(ROOT / f, src / f)
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                          "-w", str(tmp_path / "dist"), str(src)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-2000:]
    (wheel,) = (tmp_path / "dist").glob("bulletrace-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for f in ("bulletrace/worlds/flat.yaml", "bulletrace/worlds/tight.yaml", "bulletrace/worlds/quadrotor.urdf",
              "bulletrace/worlds/gate.urdf", "bulletrace/worlds/laps/flat/manifest.yaml",
              "bulletrace/worlds/laps/README.md"):
        assert f in names, f
    assert sum(n.startswith("bulletrace/worlds/laps/flat/") and n.endswith(".csv") for n in names) == 36
    assert not any(n.startswith(("tests/", "tools/", "runs/", "models/")) for n in names)
    # Installed into a folder of its own and imported from an unrelated directory.
    site = tmp_path / "site"
    res = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site),
                          str(wheel)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-2000:]
    code = ("import bulletrace, sys; from bulletrace.sim.track import load_track; from bulletrace.flights.laps import "
            "select_laps; from bulletrace.trajectory import lap_dir, load_lap; from bulletrace.sim.world import World\n"
            "t = load_track('flat'); laps = select_laps('flat', ['test'])\n"
            "lap = load_lap(lap_dir('flat') / 'test_00.csv', t)\n"
            "w = World(t); w.close()\n"
            "print(bulletrace.__file__, t.n_gates, len(laps), round(lap.lap_time, 2))")
    work = tmp_path / "elsewhere"
    work.mkdir()
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=work,
                         env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"})
    assert run.returncode == 0, run.stderr[-2000:]
    where, n_gates, n_laps, lap_time = run.stdout.split()
    assert where.startswith(str(site)) and n_gates == "10" and n_laps == "18" and 10.0 < float(lap_time) < 16.0
    # The console script: every command from the install, one-line errors, and a real flight.
    script = site / "bin" / "bulletrace"
    assert script.exists()
    env = {"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"}
    helped = subprocess.run([str(script), "--help"], capture_output=True, text=True, cwd=work, env=env)
    assert helped.returncode == 0 and "make-laps" in helped.stdout and "train-controller" in helped.stdout
    bad = subprocess.run([str(script), "fly", "--ckpt", "nope.pt"], capture_output=True, text=True, cwd=work, env=env)
    assert bad.returncode == 2 and bad.stderr.startswith("bulletrace fly: error: --ckpt nope.pt")
    unknown = subprocess.run([str(script), "flyy"], capture_output=True, text=True, cwd=work, env=env)
    assert unknown.returncode == 2 and "unknown command 'flyy'" in unknown.stderr
    # a shipped model named, not pathed: the models are package data
    shipped = {"bulletrace/models/vision_gatemap.pt", "bulletrace/models/oracle.pt", "bulletrace/models/README.md"}
    assert shipped <= names
    flown = subprocess.run([str(script), "fly", "--ckpt", "oracle", "--laps", "test_00", "--no-video", "--out",
                            str(work / "fly")], capture_output=True, text=True, cwd=work, env=env)
    assert flown.returncode == 0, flown.stderr[-2000:]
    assert "success 1/1" in flown.stdout and (work / "fly" / "results.json").exists()
