"""The demo: one flight with the FPV camera on, written where a person looks (runs/demo/)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from bulletrace.camera import CameraConfig
from bulletrace.control.pilot import Waypoint, WaypointPilot
from bulletrace.plots import top_down
from bulletrace.rollout import Episode, RolloutConfig, rollout
from bulletrace.track import Track, load_track
from bulletrace.video import hud, write_mp4
from bulletrace.world import QuadState, World, WorldConfig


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


def fpv_video(path: Path, episode: Episode, fps: float) -> Path:
    """FPV MP4 with a small HUD (time, speed, next gate)."""
    frames = []
    for t, f in zip(episode.frame_t, episode.frames):
        k = min(np.searchsorted(episode.t, t), len(episode.t) - 1)
        v = np.linalg.norm(episode.state[k, 7:10])
        passed = sum(1 for tg in episode.events.get("gate_times", []) if tg <= t)
        frames.append(hud(f, [f"t {t:5.2f} s", f"v {v:4.1f} m/s", f"gates {passed}"]))
    return write_mp4(path, frames, fps)


def run_demo(out_dir: str | Path = "runs/demo", track: str = "flat", width: int = 400, height: int = 300,
             camera_hz: float = 15.0, duration: float = 12.0) -> dict:
    """Fly the scripted demo and write ``fpv.mp4``, ``top_down.png`` and ``summary.json`` under ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tr = load_track(track)
    with World(tr, WorldConfig(camera=CameraConfig(width=width, height=height, rate_hz=camera_hz))) as world:
        pilot = WaypointPilot(scripted_waypoints(tr))
        start = QuadState.hover(tr.start_position, tr.start_yaw)
        ep = rollout(world, pilot, initial_state=start,
                     config=RolloutConfig(duration=duration, camera_hz=camera_hz))
    files = {
        "fpv": str(fpv_video(out / "fpv.mp4", ep, camera_hz)),
        "top_down": str(top_down(out / "top_down.png", tr, {"flown": ep.state[:, :3]},
                                 title=f"scripted flight on '{tr.name}'")),
    }
    summary = {"pilot": "scripted", "track": tr.name, "gates_passed": ep.gates_passed,
               "collision": ep.events.get("collision"), "flight_time_s": float(ep.t[-1] - ep.t[0]),
               "frames": int(len(ep.frame_t)), "files": files}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
