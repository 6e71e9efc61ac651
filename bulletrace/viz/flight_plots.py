"""What a person looks at after flying a controller: the FPV video with the controller's
front end drawn on it, and the flown paths over the reference from above.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bulletrace.sim.camera_model import default_camera_model
from bulletrace.types import Episode
from bulletrace.vision.overlay import draw_attention
from bulletrace.viz.plots import draw_track, save_figure, top_down
from bulletrace.viz.video import hud


def controller_overlay(episode: Episode, K: np.ndarray, n_gates: int, label: str = "") -> list[np.ndarray]:
    """FPV frames of ``episode`` with its front-end outputs: the 40 sampled feature tracks
    (dots and velocity arrows), the attention features as a heat map (19×25, red), the image
    baseline's input as an inset, or GateNet's measurement of the next gate (a ring where it puts
    the centre, its range in m; grey when it says the gate is out of view); and a HUD (time, speed,
    gates, who flies; "no front end" for a flight that reads no camera, e.g. the oracle or the
    expert). Frames narrower than 320 px are enlarged (nearest pixel) so the HUD fits.
    """
    if episode.frames is None:
        raise ValueError("this episode kept no frames: fly it with keep_frames to make a video")
    fe, out = episode.front_end, []
    t_net = float(episode.meta.get("t_network", episode.t[0]))
    zoom = max(1, int(np.ceil(320 / episode.frames[0].shape[1]))) if len(episode.frames) else 1
    K = np.asarray(K, dtype=float).copy()
    K[:2, :2] *= zoom
    K[:2, 2] = (K[:2, 2] + 0.5) * zoom - 0.5  # pixel centres stay centres
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    for k, (t, frame) in enumerate(zip(episode.frame_t, episode.frames)):
        f = frame.copy() if zoom == 1 else cv2.resize(frame, None, fx=zoom, fy=zoom, interpolation=cv2.INTER_NEAREST)
        if "attention" in fe:  # the 19×25 feature grid, stretched to its own range
            a = fe["attention"][k][:475].reshape(19, 25).astype(np.float32)  # "map" features: + 4 moments
            f = draw_attention(f, a - a.min(), color=(255, 40, 40), alpha=0.5)
        if "tracks" in fe:
            for x, y, vx, vy, _ in fe["tracks"][k]:
                u, v = fx * x + cx, fy * y + cy
                cv2.arrowedLine(f, (int(u), int(v)), (int(u + 0.1 * fx * vx), int(v + 0.1 * fy * vy)),
                                (40, 255, 40), 1, cv2.LINE_AA, tipLength=0.3)
                cv2.circle(f, (int(u), int(v)), 2, (40, 255, 40), -1, cv2.LINE_AA)
        if "gate" in fe:  # GateNet: the measured centre (body frame) drawn through the camera's mount
            _draw_gate_measurement(f, fe["gate"][k], bool(fe["gate_visible"][k]), K)
        if "image" in fe:  # the network's input as an inset, at most a third of the frame
            ih, iw = fe["image"].shape[1:3]
            scale = max(1, min(f.shape[0] // (3 * ih), f.shape[1] // (3 * iw)))
            small = cv2.resize(fe["image"][k], (iw * scale, ih * scale), interpolation=cv2.INTER_NEAREST)
            small = small[: f.shape[0] // 3, : f.shape[1] // 3]
            h, w = small.shape[:2]
            f[-h - 4:-4, -w - 4:-4] = small
        i = min(np.searchsorted(episode.t, t), len(episode.t) - 1)
        passed = sum(1 for tg in episode.events.get("gate_times", []) if t_net - 1e-9 <= tg <= t)
        who = "expert (lead-in)" if t < t_net - 1e-9 else (label or "network")
        lines = [f"t {t - t_net:+5.2f} s  v {np.linalg.norm(episode.state[i, 7:10]):4.1f} m/s",
                 f"gates {passed}/{n_gates}  {who}"]
        if not fe and t >= t_net - 1e-9:  # nothing drawn: say why, so a blind flight is not taken for a camera's
            lines.append("no front end: flies on the state")
        f = hud(f, lines)
        out.append(f)
    return out


def _draw_gate_measurement(frame: np.ndarray, centre_body: np.ndarray, visible: bool, K: np.ndarray) -> None:
    """A ring at GateNet's measured gate centre (projected with the default camera mount) and its range."""
    cam = default_camera_model()
    c = cam.R_body_cam.T @ (np.asarray(centre_body, dtype=float) - cam.mount)  # body -> OpenCV camera
    if c[2] <= 1e-3:
        return
    u, v = K[0, 0] * c[0] / c[2] + K[0, 2], K[1, 1] * c[1] / c[2] + K[1, 2]
    colour = (255, 220, 0) if visible else (160, 160, 160)
    r = max(3, int(0.75 * K[0, 0] / max(float(np.linalg.norm(c)), 0.5)))  # a 1.5 m gate's half width
    cv2.circle(frame, (int(u), int(v)), r, colour, 1, cv2.LINE_AA)
    cv2.putText(frame, f"{np.linalg.norm(c):.1f} m", (int(u) + r + 2, int(v)), cv2.FONT_HERSHEY_SIMPLEX, 0.3,
                colour, 1, cv2.LINE_AA)


def paths_plot(path: str | Path, track: Any, episodes: list[tuple[str, Episode | np.ndarray]],
               reference: Any = None, title: str = "") -> Path:
    """Top-down PNG: the reference (grey) and each flown path: an Episode, (N, 3) positions or (N, 4)
    rows of (t, x, y, z) as :func:`bulletrace.evaluation.protocol.write_paths` stores them.
    """
    paths: dict[str, np.ndarray] = {}
    if reference is not None:
        times = reference.sample_times(50.0)
        starts = [float(ep.t[0]) if isinstance(ep, Episode) else float(np.asarray(ep)[0, 0])
                  for _, ep in episodes if isinstance(ep, Episode) or np.asarray(ep).shape[1] == 4]
        if starts and min(starts) < times[0]:  # flights start on the lap's lead-in: draw it, so distances line up
            times = np.r_[np.arange(min(starts), times[0], 0.02), times]
        paths["reference"] = reference.sample(times).p  # the lap's own straight-line continuation before t0
    for name, ep in episodes:
        paths[name] = ep.state[:, :3] if isinstance(ep, Episode) else np.asarray(ep)[:, -3:]
    return top_down(path, track, paths, title=title)


def outcomes_plot(path: str | Path, track: Any, paths: dict[str, np.ndarray], rows: list[dict[str, Any]],
                  title: str = "") -> Path:
    """Top-down PNG of every flight of an evaluation over the track: completed laps green, the
    others red with a cross where they ended (``paths``: episode -> (N, 4) rows of t, x, y, z as
    :func:`bulletrace.evaluation.protocol.write_paths` stores them; ``rows``: results.json's flights).
    """
    import matplotlib.pyplot as plt


    fig, ax = plt.subplots(figsize=(10, 5.8), dpi=120)
    draw_track(ax, track)
    ok = sum(bool(r["success"]) for r in rows if r["episode"] in paths)
    for r in rows:
        p = paths.get(r["episode"])
        if p is None or not len(p):
            continue
        good = bool(r["success"])
        ax.plot(p[:, 1], p[:, 2], lw=0.8, color="tab:green" if good else "tab:red", alpha=0.45 if good else 0.8,
                zorder=4 if good else 5)
        if not good:
            ax.plot(p[-1, 1], p[-1, 2], "x", color="darkred", ms=6, mew=1.5, zorder=6)
    handles = [plt.Line2D([], [], color="tab:green", label=f"completed ({ok})"),
               plt.Line2D([], [], color="tab:red", marker="x", mec="darkred",
                          label=f"not completed ({len(paths) - ok}; x: where it ended)")]
    ax.legend(handles=handles, loc="upper right", fontsize=8)
    ax.set_title(title)
    return save_figure(fig, path)
