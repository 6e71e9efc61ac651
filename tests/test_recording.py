"""The Rerun recording of a flight (bulletrace.viz.recording), read back from the file: entity
paths, row counts and values, not a viewer."""

import sys

import numpy as np
import pytest


@pytest.fixture(scope="module")
def flight():
    """A 2 s expert flight of test_00 with 160×120 frames at 10 Hz and the tracks front end."""
    from bulletrace.control.mpc import MPCConfig, MPCExpert
    from bulletrace.flights.rollout import RolloutConfig, rollout
    from bulletrace.sim.camera import CameraConfig
    from bulletrace.sim.track import load_track
    from bulletrace.sim.world import World, WorldConfig
    from bulletrace.trajectory import lap_dir, load_lap
    from bulletrace.vision.frontend import TracksFrontEnd

    tr = load_track("flat")
    lap = load_lap(lap_dir("flat") / "test_00.csv", tr)
    with World(tr, WorldConfig(camera=CameraConfig(width=160, height=120))) as world:
        K = world.require_camera().K
        ep = rollout(world, MPCExpert(MPCConfig()), lap, config=RolloutConfig(duration=2.0, camera_hz=10.0,
                                                                               keep_frames=True),
                     front_end=TracksFrontEnd(K), rng=np.random.default_rng(0))
    return tr, lap, K, ep


def _read(path):
    """entity path -> (rows, {column name: arrow column}) of a recording."""
    from rerun.chunk import RrdReader

    out = {}
    for chunk in RrdReader(path).stream().collect().stream():
        rb = chunk.to_record_batch()
        rows, cols = out.get(str(chunk.entity_path), (0, {}))
        out[str(chunk.entity_path)] = (rows + chunk.num_rows, {**cols, **dict(zip(rb.schema.names, rb.columns))})
    return out


def test_a_flight_reads_back_with_its_scene_pose_frames_and_commands(tmp_path, flight):
    pytest.importorskip("rerun", reason="the rerun extra (pip install 'bulletrace[rerun]') is part of .[dev]")
    from bulletrace.viz.recording import write_recording

    tr, lap, K, ep = flight
    path = write_recording(tmp_path / "flight.rrd", ep, tr, K, name="expert", reference=lap, also=[("twin", ep)])
    got = _read(path)
    n, f = len(ep.t), len(ep.frame_t)
    assert {f"/world/gates/{i}" for i in range(tr.n_gates)} <= set(got)
    for static in ("/world/arena", "/world/reference", "/world/flown", "/world/twin/flown"):
        assert got[static][0] == 1, static
    assert got["/world/drone"][0] == n and got["/world/twin/drone"][0] == n
    assert got["/world/drone/camera/image"][0] == f and got["/world/drone/camera/image/tracks"][0] == f
    for c in ("c", "wx", "wy", "wz"):
        for who in ("executed", "policy", "expert"):
            assert got[f"/commands/{c}/{who}"][0] == n
    # values: the pose is the flight's (position m; quaternion stored x, y, z, w)
    cols = got["/world/drone"][1]
    trans = np.array(cols["Transform3D:translation"].to_pylist())[:, 0]
    quat = np.array(cols["Transform3D:quaternion"].to_pylist())[:, 0]
    np.testing.assert_allclose(trans, ep.state[:, :3], atol=1e-5)
    np.testing.assert_allclose(quat, ep.state[:, [4, 5, 6, 3]], atol=1e-6)
    thrust = np.array(got["/commands/c/executed"][1]["Scalars:scalars"].to_pylist())[:, 0]
    np.testing.assert_allclose(thrust, ep.command[:, 0], rtol=1e-6)
    assert not [p for p in tmp_path.iterdir() if "tmp" in p.name], "the temporary file is renamed"


def test_expert_commands_are_computed_where_the_flight_had_no_expert(tmp_path, flight):
    """An evaluation flight records no expert: the recording solves the MPC at its states, and those
    commands agree with the expert that flew it (same states, same reference) within 0.5 m/s² RMS."""
    pytest.importorskip("rerun", reason="the rerun extra is part of .[dev]")
    from dataclasses import replace

    from bulletrace.viz.recording import expert_commands

    tr, lap, K, ep = flight
    rows = slice(0, len(ep.t), 4)  # the record rate is 100 Hz; the expert re-solves at 25 Hz
    sub = replace(ep, t=ep.t[rows], state=ep.state[rows])
    u = expert_commands(sub, lap, rate_hz=25.0)
    assert u.shape == (len(sub.t), 4) and np.isfinite(u).all()
    rms = np.sqrt(np.mean((u[:, 0] - ep.command[rows, 0]) ** 2))  # the expert flew: its commands were executed
    assert rms < 0.5, rms


def test_without_the_extra_one_line_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    from bulletrace.commands import cli, load

    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun raises ImportError
    fly = load("fly")
    code = cli.run(fly.main, fly.build_parser(), ["--ckpt", "expert", "--out", str(tmp_path / "f"),
                                                  "--rerun", str(tmp_path / "f.rrd")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert "pip install 'bulletrace[rerun]'" in err[0]
    assert not (tmp_path / "f" / "results.json").exists(), "refused before flying"
