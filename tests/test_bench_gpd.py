"""The gym-pybullet-drones side-by-side benchmark's plumbing (the benchmark itself is a tool run:
docs/bench.md); no package is installed here."""

import sys
from pathlib import Path

import pytest

from bulletrace.bench import gpd as bench_gpd


def test_the_scene_given_to_the_other_simulator_is_the_tracks_gates():
    from bulletrace.sim.track import load_track

    track = load_track("flat")
    scene = bench_gpd._scene(track)
    assert len(scene) == track.n_gates == 10
    for i, gate in enumerate(scene):
        assert Path(gate["urdf"]).is_file() and gate["pos"] == pytest.approx(track.positions[i].tolist())
        assert sum(q * q for q in gate["quat"]) == pytest.approx(1.0)


def test_a_python_without_gym_pybullet_drones_is_one_clear_error():
    last_line = "gym-pybullet-drones flight failed in .*: ModuleNotFoundError: No module named .gym_pybullet_drones.$"
    with pytest.raises(bench_gpd.BenchSetupError, match=last_line):
        bench_gpd.gpd_flight(Path(sys.executable))


def test_an_installed_source_is_not_installed_again(tmp_path, monkeypatch):
    """The marker names the source installed: the same source makes no pip call, another one does."""
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    (venv / "bin" / "python").write_text("")
    (venv / "bulletrace-gpd-source.txt").write_text("/src/a")
    calls = []
    monkeypatch.setattr(bench_gpd, "_pip", lambda python, *args: calls.append(args))
    assert bench_gpd.scratch_venv("/src/a", venv) == venv / "bin" / "python" and calls == []
    bench_gpd.scratch_venv("/src/b", venv)
    assert calls == [("--no-deps", "--force-reinstall", "/src/b")]
    assert (venv / "bulletrace-gpd-source.txt").read_text() == "/src/b"
