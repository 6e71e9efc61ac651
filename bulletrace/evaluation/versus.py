"""``make demo``: a trained controller and the MPC expert fly the same lap, shown side by side.

Both flights go through the evaluation (:func:`bulletrace.evaluation.protocol.evaluate`, one flight
each, the same unperturbed start, the expert flying the 0.5 s lead-in of the controller's
flight): the video puts the two FPV views next to each other (each with its HUD: time,
speed, gates, who flies; the controller's front end drawn on its side), the top-down plot
shows both paths over the reference, and the summary gives gates and lap time of each.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from bulletrace.dataset import EpisodeDataset, read_episode
from bulletrace.evaluation.fly import trained_camera
from bulletrace.evaluation.protocol import EvalConfig, evaluate
from bulletrace.sim.camera import CameraConfig, CameraModel
from bulletrace.sim.track import load_track
from bulletrace.tables import table, write_text_atomic
from bulletrace.trajectory import lap_dir, load_lap
from bulletrace.viz.flight_plots import controller_overlay, paths_plot
from bulletrace.viz.recording import require_rerun, write_recording
from bulletrace.viz.video import write_mp4


def side_by_side(left: list[np.ndarray], right: list[np.ndarray], gap: int = 4) -> list[np.ndarray]:
    """Frames of two videos next to each other (``gap`` px of black between); the shorter
    one holds its last frame, dimmed, until the longer one ends.
    """
    if not left or not right:
        raise ValueError("side_by_side needs frames on both sides")

    def at(frames: list[np.ndarray], k: int) -> np.ndarray:
        return frames[k] if k < len(frames) else (frames[-1] * 0.5).astype(np.uint8)

    h = max(left[0].shape[0], right[0].shape[0])
    out = []
    for k in range(max(len(left), len(right))):
        a, b = at(left, k), at(right, k)
        frame = np.zeros((h, a.shape[1] + gap + b.shape[1], 3), dtype=np.uint8)
        frame[: a.shape[0], : a.shape[1]] = a
        frame[: b.shape[0], a.shape[1] + gap:] = b
        out.append(frame)
    return out


def _label(checkpoint: str) -> str:
    return f"{Path(checkpoint).stem} controller"


def run_versus(checkpoint: str, out_dir: str | Path = "runs/demo", track: str = "flat", lap: str = "test_00",
               width: int | None = None, height: int | None = None, camera_hz: float | None = None, seed: int = 0,
               progress: bool = True, laps_dir: str | None = None, rerun: str | Path | None = None
               ) -> dict[str, Any]:
    """Fly ``checkpoint`` and the expert on ``lap`` (of ``laps_dir``, default next to the track file);
    write ``versus.mp4``, ``top_down.png`` and
    ``summary.json`` under ``out_dir`` (the flights under ``controller/`` and ``expert/``);
    ``rerun``: also a Rerun recording of the controller's flight there, with the expert's commands
    at its states and the expert's own flight beside it (:mod:`bulletrace.viz.recording`).
    """
    if rerun is not None:
        require_rerun()  # before flying: the missing extra is said in one line
    width, height, camera_hz = trained_camera(checkpoint, width, height, camera_hz, progress)
    out = Path(out_dir)
    cfg = EvalConfig(track=track, laps=[lap], repetitions=1, perturb_pos=0.0, perturb_vel=0.0, seed=seed,
                     laps_dir=laps_dir, width=width, height=height, camera_hz=camera_hz)
    tr = load_track(track)
    K = CameraModel(CameraConfig(width=width, height=height)).K
    flights, rows = {}, []
    for who, ckpt in (("controller", checkpoint), ("expert", "expert")):
        evaluate(ckpt, cfg, out / who, video_flights=1, progress=progress)
        row = json.loads((out / who / "results.json").read_text())["flights"][0]
        ep, _ = read_episode(EpisodeDataset(out / who / "flights").path(row["episode"]))
        name = _label(checkpoint) if who == "controller" else "MPC expert"
        flights[name] = (ep, row)
        rows.append({"who": name, "gates": f"{row['gates']}/{tr.n_gates}",
                     "lap_time_s": row["lap_time"], "collision": row["collision"] or "none",
                     "mean_err_m": row["mean_err_m"]})
    (c_name, (c_ep, _)), (e_name, (e_ep, _)) = flights.items()
    reference = load_lap(lap_dir(track, laps_dir) / f"{lap}.csv", tr)
    for r, (ep, _) in zip(rows, flights.values()):
        r["path_err_m"] = path_error(ep.state[:, :3], reference)
    frames = side_by_side(controller_overlay(c_ep, K, tr.n_gates, c_name),
                          controller_overlay(e_ep, K, tr.n_gates, e_name))
    files = {"video": str(write_mp4(out / "versus.mp4", frames, camera_hz)),
             "top_down": str(paths_plot(out / "top_down.png", tr, [(c_name, c_ep), (e_name, e_ep)], reference,
                                        title=f"{c_name} vs MPC expert on {tr.name}, lap {lap}"))}
    if rerun is not None:
        files["rerun"] = str(write_recording(rerun, c_ep, tr, K, name=f"{c_name} on {lap}", reference=reference,
                                             camera=CameraModel(CameraConfig(width=width, height=height)),
                                             also=[("expert", e_ep)]))
    summary = {"checkpoint": checkpoint, "track": tr.name, "lap": lap, "n_gates": tr.n_gates, "flights": rows,
               "files": files}
    write_text_atomic(out / "summary.json", json.dumps(summary, indent=2, default=float))
    return summary


def path_error(positions: np.ndarray, reference: Any, step: float = 0.02) -> float:
    """Mean distance (m) from each flown position (n, 3; world frame) to the reference lap's path
    (sampled every ``step`` s), regardless of when the reference was there.
    """
    path = reference.sample(reference.sample_times(1.0 / step)).p
    d = [np.min(np.linalg.norm(path - p, axis=1)) for p in np.asarray(positions, dtype=float)]
    return float(np.mean(d)) if d else float("nan")


#: What the versus table's two error columns measure (printed under it).
VERSUS_LEGEND = ("error to timed ref.: mean distance to where the reference lap is at the same time (the expert "
                 "tracks that);\nerror to path: mean distance to the nearest point of the reference's path (a "
                 "controller that flies the line ahead of or behind the clock is measured by this one)")


def versus_table(summary: dict[str, Any]) -> str:
    """The terminal table of :func:`run_versus`'s summary (:data:`VERSUS_LEGEND` says what the errors are)."""
    return table([{"who": r["who"], "gates": r["gates"], "lap time [s]": r["lap_time_s"],
                   "collision": r["collision"], "error to timed ref. [m]": r["mean_err_m"],
                   "error to path [m]": r.get("path_err_m")} for r in summary["flights"]], digits=2)
