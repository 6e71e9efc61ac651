"""The demo: one flight with the FPV camera on, written where a person looks (runs/demo/)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from bulletrace.control.mpc import MPCExpert
from bulletrace.control.pilot import Waypoint, WaypointPilot
from bulletrace.files import write_text_atomic
from bulletrace.flights.rollout import Episode, RolloutConfig, rollout
from bulletrace.sim.camera import CameraConfig
from bulletrace.sim.camera_model import CameraModel
from bulletrace.sim.track import Track, load_track
from bulletrace.sim.world import QuadState, World, WorldConfig
from bulletrace.trajectory import SampledLap, lap_dir, load_lap
from bulletrace.vision.attention.gaze import model_gaze
from bulletrace.vision.attention.maps import attention_maps_for_frames
from bulletrace.vision.frontend import TracksFrontEnd
from bulletrace.vision.overlay import draw_attention, draw_gaze, draw_tracks
from bulletrace.viz.plots import top_down, tracking_error
from bulletrace.viz.recording import require_rerun, write_recording
from bulletrace.viz.video import hud, write_mp4


def scripted_waypoints(track: Track) -> list[Waypoint]:
    """Take off from the start, climb to gate height, turn towards gate 0 and fly through it."""
    p0 = track.start_position
    g0, n0 = track.positions[0], track.normals[0]
    yaw0 = float(track.yaws[0])
    approach = g0 - 3.0 * n0
    to_gate = math.atan2(approach[1] - p0[1], approach[0] - p0[0])
    return [
        Waypoint((p0[0], p0[1], g0[2]), track.start_yaw, radius=0.25, hold=0.5),  # climb
        Waypoint((p0[0], p0[1], g0[2]), to_gate, radius=0.25, hold=1.0),  # turn towards the gate
        Waypoint(tuple(approach), yaw0, radius=0.5),
        Waypoint(tuple(g0 + 4.0 * n0), yaw0, radius=0.5),
    ]


def overlay_frames(episode: Episode, world: World, track: Track, rng: np.random.Generator,
                   reference=None) -> list[np.ndarray]:
    """FPV frames with the front ends drawn: the 40 feature tracks the controllers read (arrows; the
    tracks front end ran in the loop, ``episode.front_end``), modelled gaze attention (blue).
    """
    poses = SampledLap.from_states(episode.t, episode.state, np.asarray(episode.events.get("gate_times", [])))
    gaze = model_gaze(poses, track, world.require_camera(), rng)
    if episode.frames is None:
        raise ValueError("the demo's overlay needs the flight's frames (fly it with keep_frames)")
    h, w = episode.frames.shape[1:3]
    maps, valid = attention_maps_for_frames(gaze.t, gaze.px, episode.frame_t, (h, w))
    K = world.require_camera().K
    out = []
    for k, (t, frame) in enumerate(zip(episode.frame_t, episode.frames)):
        tracks = episode.front_end["tracks"][k]
        pixels = tracks[:, :2] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
        counts = np.round(tracks[:, 4] * 10).astype(int)  # count term = min(count, 10) / 10 (TrackerConfig)
        f = draw_attention(frame, maps[k], color=(40, 90, 255)) if valid[k] else frame
        f = draw_tracks(f, pixels, tracks, K, counts=counts)
        g = np.argmin(np.abs(gaze.t - t))
        f = draw_gaze(f, gaze.px[g])
        i = min(np.searchsorted(episode.t, t), len(episode.t) - 1)
        v = np.linalg.norm(episode.state[i, 7:10])
        err = np.linalg.norm(episode.state[i, :3] - episode.reference[i, :3]) if reference is not None else np.nan
        passed = sum(1 for tg in episode.events.get("gate_times", []) if tg <= t)
        n_feat = int(episode.front_end["n_tracks"][k])
        lines = [f"t {t:5.2f} s  v {v:4.1f} m/s", f"gates {passed}/{track.n_gates}  features {n_feat}"]
        if np.isfinite(err):
            lines.append(f"tracking error {err:4.2f} m")
        out.append(hud(f, lines))
    return out


def run_demo(out_dir: str | Path = "runs/demo", track: str = "flat", lap: str = "train_00", pilot: str = "expert",
             width: int = 400, height: int = 300, camera_hz: float = 15.0, seed: int = 0,
             laps_dir: str | None = None, rerun: str | Path | None = None) -> dict:
    """Fly the demo and write ``fpv.mp4``, ``top_down.png``, ``tracking_error.png``, ``summary.json``.

    ``pilot="expert"``: the MPC expert flies reference lap ``lap`` of ``track``; ``"scripted"``:
    a waypoint pilot takes off, climbs, turns towards gate 0 and flies through it. ``rerun``: also
    a Rerun recording of the flight there (:mod:`bulletrace.viz.recording`).
    """
    if rerun is not None:
        require_rerun()  # before flying: the missing extra is said in one line
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tr = load_track(track)
    reference = None
    with World(tr, WorldConfig(camera=CameraConfig(width=width, height=height))) as world:
        if pilot == "expert":
            reference = load_lap(lap_dir(track, laps_dir) / f"{lap}.csv", tr)
            ep = rollout(world, MPCExpert(), reference=reference,
                         config=RolloutConfig(camera_hz=camera_hz, extra_time=1.0, finish_hold_s=1.0),
                         front_end=TracksFrontEnd(world.require_camera().K), rng=np.random.default_rng(seed))
        elif pilot == "scripted":
            start = QuadState.hover(tr.start_position, tr.start_yaw)
            ep = rollout(world, WaypointPilot(scripted_waypoints(tr)), initial_state=start,
                         config=RolloutConfig(duration=12.0, camera_hz=camera_hz),
                         front_end=TracksFrontEnd(world.require_camera().K), rng=np.random.default_rng(seed))
        else:
            raise ValueError(f"pilot must be 'expert' or 'scripted', got {pilot!r}")
        frames = overlay_frames(ep, world, tr, np.random.default_rng(seed), reference)
    files = {"fpv": str(write_mp4(out / "fpv.mp4", frames, camera_hz))}
    paths = {"flown": ep.state[:, :3]}
    if reference is not None:
        paths["reference"] = reference.sample(reference.sample_times(50.0)).p
        err = ep.position_error()
        files["tracking_error"] = str(tracking_error(out / "tracking_error.png", ep.t, err,
                                                     ep.events.get("gate_times", []),
                                                     title=f"MPC expert on {track}/{lap}"))
    if rerun is not None:
        camera = CameraModel(CameraConfig(width=width, height=height))
        files["rerun"] = str(write_recording(rerun, ep, tr, camera.K, name=f"{pilot} demo", camera=camera))
    title = f"{pilot} on '{tr.name}'" + (f", lap {lap}" if reference is not None else "")
    files["top_down"] = str(top_down(out / "top_down.png", tr, paths, title=title))
    summary = {"pilot": pilot, "track": tr.name, "lap": lap if reference is not None else None, "n_gates": tr.n_gates,
               "gates_passed": ep.gates_passed, "collision": ep.events.get("collision"),
               "lap_time_s": ep.events.get("lap_time"),
               "reference_lap_time_s": float(reference.lap_time) if reference is not None else None,
               "mean_tracking_error_m": float(np.nanmean(ep.position_error())) if reference is not None else None,
               "max_tracking_error_m": float(np.nanmax(ep.position_error())) if reference is not None else None,
               "flight_time_s": float(ep.t[-1] - ep.t[0]), "frames": int(len(ep.frame_t)), "files": files}
    write_text_atomic(out / "summary.json", json.dumps(summary, indent=2, default=float))
    return summary
