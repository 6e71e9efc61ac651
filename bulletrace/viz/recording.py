"""A flight you can scrub through: one episode written as a Rerun recording (``.rrd``).

Optional (``pip install 'bulletrace[rerun]'``, the ``rerun-sdk`` package); open the file with
``rerun FILE.rrd``. What is logged (entity paths; ``sim_time`` is the flight's clock in s):

- ``world/gates/<i>``: each gate's opening and outer frame (static line strips, world m);
  ``world/arena``: the flying volume (a static box); ``world/reference``: the reference lap's
  path; ``world/flown``: the flown path (both static line strips).
- ``world/drone``: the drone's pose over time (position, attitude); ``world/drone/camera``: the
  FPV camera's mount and pinhole, with ``world/drone/camera/image`` the FPV frames and, drawn on
  them, the front end's output: ``…/image/tracks`` (the sampled feature tracks, points and
  velocity arrows), ``…/image/attention`` (the 19×25 attention features, a heat map), ``…/image/gate``
  (GateNet's measured gate centre, with its range in m).
- ``commands/<c|wx|wy|wz>/<executed|policy|expert>``: the commands (m/s², rad/s) and, where the
  flight had no expert alongside, the MPC expert's command at each recorded state
  (:func:`expert_commands`); ``flight/speed`` (m/s), ``flight/position_error`` (m, to the
  reference) and ``flight/expert_acting``.

The file is written to a temporary name and renamed when complete.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from bulletrace.control.mpc import MPCConfig, MPCExpert
from bulletrace.files import atomic_output
from bulletrace.sim.camera_model import CameraModel
from bulletrace.types import Episode, Observation

COMMANDS = ("c", "wx", "wy", "wz")
INSTALL_HINT = "rerun recordings need the rerun extra: pip install 'bulletrace[rerun]' (the rerun-sdk package)"


class RerunMissing(ValueError):
    """The optional ``rerun-sdk`` package is not installed (the message says how to install it; a
    ValueError so the tools print it as their one-line error).
    """


def require_rerun() -> Any:
    """The ``rerun`` module, or :class:`RerunMissing` with the one line that says how to install it."""
    try:
        import rerun
    except ImportError:
        raise RerunMissing(INSTALL_HINT) from None
    return rerun


def expert_commands(episode: Episode, reference: Any, rate_hz: float = 25.0) -> np.ndarray:
    """(N, 4) the MPC expert's command at each recorded state of ``episode`` along ``reference``
    (solved in order, warm-started, at ``rate_hz`` = the record rate); what the teacher would have
    commanded where the flight went.
    """
    expert = MPCExpert(MPCConfig(rate_hz=rate_hz))
    expert.reset()
    return np.array([expert.act(Observation(t=float(t), state=x, reference=reference))
                     for t, x in zip(episode.t, episode.state)])


def write_recording(path: str | Path, episode: Episode, track: Any, K: np.ndarray, *, name: str = "flight",
                    reference: Any = None, expert: np.ndarray | None = None, camera: Any = None,
                    also: list[tuple[str, Episode]] | None = None) -> Path:
    """Write ``episode`` (flown on ``track``, frames from a camera of intrinsics ``K``) to ``path``.

    Args:
        path: the ``.rrd`` file to write.
        episode: the flight (its frames, when kept, become the FPV images).
        track: the loaded :class:`bulletrace.sim.track.Track`.
        K: (3, 3) intrinsics of the episode's frames.
        name: the recording's name (what flew).
        reference: the reference lap (for :func:`expert_commands` when ``expert`` is None and the
            episode has no expert commands); None: no expert commands unless recorded.
        expert: (N, 4) expert commands to log instead of the episode's.
        camera: the :class:`bulletrace.sim.camera_model.CameraModel` whose mount to draw (default one).
        also: other flights of the same lap (name, episode) drawn beside it: ``world/<name>/flown``
            and ``world/<name>/drone`` (e.g. the expert's own flight in the versus demo).
    """
    rr = require_rerun()

    camera = camera if camera is not None else CameraModel()

    path = Path(path)
    if expert is None and not np.isfinite(episode.expert_command).any() and reference is not None:
        expert = expert_commands(episode, reference)
    with atomic_output(path, ".rrd") as tmp:
        rec = rr.RecordingStream("bulletrace", recording_id=f"{name}-{episode.meta.get('lap', '')}")
        rec.save(str(tmp))
        try:
            rec.send_recording_name(name)
            _log_scene(rec, rr, track, episode)
            _log_pose(rec, rr, episode, camera, np.asarray(K, dtype=float))
            _log_commands(rec, rr, episode, expert)
            for other, ep in also or []:
                key = rr.escape_entity_path_part(other)
                rec.log(f"world/{key}/flown", rr.LineStrips3D([ep.state[:, :3]], colors=[255, 60, 200]), static=True)
                _log_body(rec, rr, f"world/{key}/drone", ep, [255, 60, 200])
            if episode.frames is not None:
                _log_frames(rec, rr, episode, np.asarray(K, dtype=float), camera)
            rec.flush()
        finally:
            rec.disconnect()
    return path


def _strip(points: np.ndarray) -> np.ndarray:
    """The finite rows of ``points`` (N, 3)."""
    return points[np.isfinite(points).all(axis=1)]


def _log_scene(rec: Any, rr: Any, track: Any, episode: Episode) -> None:
    """Gates, arena, reference and flown paths (static)."""
    for i in range(track.n_gates):
        loops = [np.vstack([c, c[:1]]) for c in (track.gate_corners(i, inner=True), track.gate_corners(i, inner=False))]
        rec.log(f"world/gates/{i}", rr.LineStrips3D(loops, colors=[255, 140, 0], labels=[str(i), ""]), static=True)
    a = track.arena
    lo, hi = np.array([a.x[0], a.y[0], a.z[0]]), np.array([a.x[1], a.y[1], a.z[1]])
    rec.log("world/arena", rr.Boxes3D(centers=[(lo + hi) / 2], half_sizes=[(hi - lo) / 2], colors=[120, 120, 120]),
            static=True)
    ref = _strip(episode.reference[:, :3])
    if len(ref):
        rec.log("world/reference", rr.LineStrips3D([ref], colors=[90, 90, 255]), static=True)
    rec.log("world/flown", rr.LineStrips3D([episode.state[:, :3]], colors=[40, 200, 40]), static=True)


def _log_body(rec: Any, rr: Any, entity: str, episode: Episode, color: list[int]) -> None:
    """``entity``'s pose per record (world m, attitude) and a static box for the airframe."""
    times = rr.TimeColumn("sim_time", duration=episode.t)
    q = episode.state[:, 3:7]
    rec.send_columns(entity, indexes=[times],
                     columns=rr.Transform3D.columns(translation=episode.state[:, :3],
                                                    quaternion=np.column_stack([q[:, 1:], q[:, :1]])))
    rec.log(f"{entity}/body", rr.Boxes3D(half_sizes=[[0.15, 0.15, 0.04]], colors=[color]), static=True)


def _log_pose(rec: Any, rr: Any, episode: Episode, camera: Any, K: np.ndarray) -> None:
    """The drone's pose per record and the camera's mount and pinhole under it."""
    _log_body(rec, rr, "world/drone", episode, [40, 200, 40])
    rec.log("world/drone/camera", rr.Transform3D(translation=np.asarray(camera.mount), mat3x3=camera.R_body_cam),
            static=True)
    if episode.frames is not None:
        h, w = episode.frames.shape[1:3]
        rec.log("world/drone/camera", rr.Pinhole(image_from_camera=K, resolution=[w, h]), static=True)


def _log_commands(rec: Any, rr: Any, episode: Episode, expert: np.ndarray | None) -> None:
    """Executed, policy and expert commands, speed, position error and who flew, per record."""
    times = [rr.TimeColumn("sim_time", duration=episode.t)]
    series = {"executed": episode.command, "policy": episode.policy_command,
              "expert": episode.expert_command if expert is None else np.asarray(expert, dtype=float)}
    for who, u in series.items():
        if not np.isfinite(u).any():
            continue
        for j, c in enumerate(COMMANDS):
            rec.send_columns(f"commands/{c}/{who}", indexes=times, columns=rr.Scalars.columns(scalars=u[:, j]))
    rec.send_columns("flight/speed", indexes=times,
                     columns=rr.Scalars.columns(scalars=np.linalg.norm(episode.state[:, 7:10], axis=1)))
    err = episode.position_error()
    if np.isfinite(err).any():
        rec.send_columns("flight/position_error", indexes=times, columns=rr.Scalars.columns(scalars=err))
    rec.send_columns("flight/expert_acting", indexes=times,
                     columns=rr.Scalars.columns(scalars=episode.expert_acting.astype(float)))


def _log_frames(rec: Any, rr: Any, episode: Episode, K: np.ndarray, cam: Any) -> None:
    """The FPV frames (JPEG, quality 85) and, per frame, the front end's output in image coordinates."""
    fe, frames = episode.front_end, episode.frames
    if frames is None:
        return
    for k, (t, frame) in enumerate(zip(episode.frame_t, frames)):
        rec.set_time("sim_time", duration=float(t))
        rec.log("world/drone/camera/image", rr.Image(frame).compress(jpeg_quality=85))
        if "tracks" in fe:
            tr = np.asarray(fe["tracks"][k], dtype=float)
            uv = tr[:, :2] * [K[0, 0], K[1, 1]] + K[:2, 2]
            rec.log("world/drone/camera/image/tracks",
                    rr.Points2D(uv, radii=2.0, colors=[40, 255, 40]))
            rec.log("world/drone/camera/image/tracks/velocity",
                    rr.Arrows2D(origins=uv, vectors=0.1 * tr[:, 2:4] * [K[0, 0], K[1, 1]], colors=[40, 255, 40]))
        if "attention" in fe:
            a = np.asarray(fe["attention"][k][:475], dtype=np.float32).reshape(19, 25)
            a = (255 * (a - a.min()) / max(float(np.ptp(a)), 1e-9)).astype(np.uint8)
            h, w = frame.shape[:2]
            big = np.kron(a, np.ones((int(np.ceil(h / 19)), int(np.ceil(w / 25))), np.uint8))[:h, :w]
            heat = np.zeros((h, w, 4), np.uint8)
            heat[..., 0], heat[..., 3] = 255, big // 2
            rec.log("world/drone/camera/image/attention", rr.Image(heat))
        if "gate" in fe:
            c_cam = cam.R_body_cam.T @ (np.asarray(fe["gate"][k], dtype=float) - np.asarray(cam.mount))
            if c_cam[2] > 1e-6:
                uv = K[:2, :2] @ (c_cam[:2] / c_cam[2]) + K[:2, 2]
                seen = bool(fe["gate_visible"][k])
                rec.log("world/drone/camera/image/gate",
                        rr.Points2D([uv], radii=6.0, colors=[255, 220, 0] if seen else [150, 150, 150],
                                    labels=[f"{np.linalg.norm(fe['gate'][k]):.1f} m"]))
            else:
                rec.log("world/drone/camera/image/gate", rr.Clear(recursive=False))
