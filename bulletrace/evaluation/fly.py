"""``bulletrace fly``: fly a controller (or the expert), print the flights, write video and plot."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from bulletrace.control.controller import trained_camera as camera
from bulletrace.dataset import EpisodeDataset, read_episode
from bulletrace.estimation.accuracy import accuracy_table
from bulletrace.evaluation.protocol import (
    EvalConfig,
    evaluate,
    flights_table,
    load_paths,
    offline_errors,
    summary_lines,
)
from bulletrace.files import write_text_atomic
from bulletrace.flights.laps import select_laps
from bulletrace.flights.user_policy import PREFIX, is_policy
from bulletrace.sim.camera import CameraConfig, CameraModel
from bulletrace.sim.track import load_track
from bulletrace.trajectory import lap_dir, load_lap
from bulletrace.viz.flight_plots import controller_overlay, outcomes_plot, paths_plot
from bulletrace.viz.recording import require_rerun, write_recording
from bulletrace.viz.video import write_mp4


def fly(checkpoint: str, out_dir: str | Path, track: str = "flat", laps: list[str] | None = None,
        split: str = "test", reps: int = 1, perturb_pos: float = 0.2, perturb_vel: float = 0.5, seed: int = 0,
        workers: int = 1, width: int | None = None, height: int | None = None, camera_hz: float | None = None,
        video: bool = True,
        offline: bool = False, progress: bool = True, echo: bool = True,
        laps_dir: str | None = None, state_source: str = "ground_truth", rerun: str | Path | None = None
        ) -> dict[str, Any]:
    """Evaluate ``checkpoint`` on ``laps`` (default: the first lap of ``split``) and write
    ``results.json``, ``fpv.mp4`` (first flight) and ``top_down.png`` under ``out_dir``;
    with ``offline``, also the command errors against the flying MPC (``offline.json``).
    ``laps_dir``: the track's laps folder (default next to the track file, :func:`lap_dir`);
    ``state_source``: what the controller flies on, ``ground_truth`` or ``estimate`` (the EKF);
    ``rerun``: also write the first flight as a Rerun recording there (:mod:`bulletrace.viz.recording`);
    ``width``, ``height`` (px), ``camera_hz``: None for the camera the controller was trained with
    (400x300 at 15 Hz for the expert and for controllers that record none).
    """
    if rerun is not None:
        require_rerun()  # before flying: the missing extra is said in one line
    if not laps:
        laps = [Path(select_laps(track, [split], laps_dir)[0]["file"]).stem]
    width, height, camera_hz = trained_camera(checkpoint, width, height, camera_hz, echo)
    cfg = EvalConfig(track=track, laps=list(laps), laps_dir=laps_dir, repetitions=reps, perturb_pos=perturb_pos,
                     perturb_vel=perturb_vel, seed=seed, width=width, height=height, camera_hz=camera_hz,
                     state_source=state_source)
    out = Path(out_dir)
    summary = evaluate(checkpoint, cfg, out, workers=workers, video_flights=1 if video or rerun else 0,
                       progress=progress)
    ds = EpisodeDataset(out / "flights")
    rows = json.loads((out / "results.json").read_text())["flights"]  # in flight order: the first kept frames
    tr = load_track(track)
    files = {"results": str(out / "results.json")}

    on_estimate = {"estimate": ", on the EKF's estimate", "ground_truth": ""}.get(state_source, f", {state_source}")
    name = ("MPC expert" if checkpoint == "expert" else checkpoint.removeprefix(PREFIX) if is_policy(checkpoint)
            else f"{Path(checkpoint).parent.name}/{Path(checkpoint).stem}")
    first = rows[0]["episode"] if rows else None
    if first:
        ep0, _ = read_episode(ds.path(first))
        reference = load_lap(lap_dir(track, laps_dir) / f"{rows[0]['lap']}.csv", tr)
        eps: list[tuple[str, Any]] = [(r["episode"], read_episode(ds.path(r["episode"]), frames=False)[0]) for r in rows
               if r["lap"] == rows[0]["lap"]][:12]  # the flights of the plotted reference
        laps_flown = sorted({r["lap"] for r in rows})
        more = f" (of {len(rows)} over {len(laps_flown)} laps: top_down_all.png)" if len(laps_flown) > 1 else ""
        files["top_down"] = str(paths_plot(out / "top_down.png", tr, eps, reference,
                                           title=f"{name} on {tr.name}: {len(eps)} flight(s) of "
                                                 f"{rows[0]['lap']}{more}{on_estimate}"))
        if len(laps_flown) > 1:
            files["top_down_all"] = str(outcomes_plot(
                out / "top_down_all.png", tr, load_paths(out / "paths.npz"), rows,
                title=f"{name} on {tr.name}: all {len(rows)} flights over {len(laps_flown)} laps{on_estimate}"))

        camera = CameraModel(CameraConfig(width=width, height=height))
        if video and ep0.frames is not None:
            files["fpv"] = str(write_mp4(out / "fpv.mp4", controller_overlay(ep0, camera.K, tr.n_gates, name),
                                         camera_hz))
        if rerun is not None:
            files["rerun"] = str(write_recording(rerun, ep0, tr, camera.K, name=f"{name}: {first}",
                                                 reference=reference, camera=camera))
    if offline and checkpoint != "expert" and not is_policy(checkpoint):
        errs = offline_errors(checkpoint, cfg, workers=workers, progress=progress)
        write_text_atomic(out / "offline.json", json.dumps(errs, indent=1))
        files["offline"] = str(out / "offline.json")
        summary["offline"] = errs
        if echo:
            for split, e in errs.items():
                print(f"offline ({split}, {e['ticks']} ticks): MSE " + ", ".join(f"{k} {v:.3f}" for k, v in
                                                                                e["mse"].items())
                      + " | L1 " + ", ".join(f"{k} {v:.3f}" for k, v in e["l1"].items()))
    if state_source != "ground_truth" and rows:
        accuracy = estimate_summary(ds, rows)
        files["estimate_accuracy"] = str(write_text_atomic(out / "estimate_accuracy.json",
                                                           json.dumps(accuracy, indent=1)))
        summary["estimate_accuracy"] = accuracy["splits"]
    summary["files"] = files
    if echo:
        print(flights_table(rows, tr.n_gates))
        print("\n".join(summary_lines(summary)))
        if on_estimate:
            print(f"flown on the estimate of the state (--state-source {state_source}), not ground truth; "
                  "the estimate's error (median of the flights):")
            for split, m in summary["estimate_accuracy"].items():
                print(f"  {split}: position RMS {m['ate_m']:.2f} m, velocity RMS {m['vel_rms_m_s']:.2f} m/s, yaw RMS "
                      f"{m['yaw_rms_deg']:.2f} deg, final error {m['final_err_pct']:.1f} % of {m['distance_m']:.0f} m")
        print("wrote " + ", ".join(files.values()))
    return summary


def trained_camera(checkpoint: str, width: int | None, height: int | None, camera_hz: float | None,
                   echo: bool = True) -> tuple[int, int, float]:
    """:func:`bulletrace.control.controller.trained_camera`; None for a value the user left to the
    controller (the default). Said in one line only when it replaces a value the user gave.
    """
    asked = (width, height, camera_hz)
    given = (width or DEFAULT_CAMERA[0], height or DEFAULT_CAMERA[1], camera_hz or DEFAULT_CAMERA[2])
    if is_policy(checkpoint):  # a user policy sees the camera it is given
        return given
    cam = camera(checkpoint, *given)
    replaced = [f"{a:g}" for a, c in zip(asked, cam) if a is not None and a != c]
    if echo and replaced:
        print(f"camera: {cam[0]}x{cam[1]} at {cam[2]:g} Hz, the camera this controller was trained with (its "
              f"GateNet's, or its tracks run's), in place of the {', '.join(replaced)} asked for")
    return cam


#: (width, height px, rate Hz) of the camera when neither the user nor the controller names one:
#: the evaluation protocol's defaults.
DEFAULT_CAMERA = (EvalConfig.width, EvalConfig.height, EvalConfig.camera_hz)


def estimate_summary(ds: EpisodeDataset, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The estimate's error per flight (:func:`bulletrace.estimation.accuracy.estimate_accuracy`) and
    its medians per split, for flights on a state source other than ground truth.
    """
    episodes = {r["episode"]: read_episode(ds.path(r["episode"]), frames=False)[0] for r in rows}
    flights = {row["flight"]: row for row in accuracy_table(episodes)}
    splits: dict[str, dict[str, float]] = {}
    for split in sorted({r["split"] for r in rows}):
        mine = [flights[r["episode"]] for r in rows if r["split"] == split and r["episode"] in flights]
        if mine:
            splits[split] = {k: float(np.median([f[k] for f in mine])) for k in mine[0] if k != "flight"}
    return {"flights": list(flights.values()), "splits": splits}
