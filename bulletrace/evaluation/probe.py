"""How much a front end's features say about where the drone is: a position probe.

The controllers see no position (DESIGN, "Controller inputs"): to correct a drift they must
read it from their visual features. This probe measures that directly. Along reference laps
it places the camera at the reference pose displaced by a uniform offset (±``offset_m`` on
each axis), renders the frame, computes the front end's features, and fits a small MLP that
predicts the offset (in the body frame: x forward, y left, z up) from the features and the
reference's attitude and velocity (the context the controller has too). The fit uses the
training laps; the score is R² per axis on the test laps (1 = the offset is read exactly,
0 = no better than its mean). ``context`` alone (no image) is the floor.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from bulletrace.control.privileged import gate_centre_body
from bulletrace.dataset import EpisodeDataset, read_episode
from bulletrace.geometry import quat_exp, quat_mul, quat_to_rot
from bulletrace.sim.camera import CameraConfig, CameraModel
from bulletrace.sim.race import next_gate_at
from bulletrace.sim.track import load_track
from bulletrace.sim.world import World, WorldConfig
from bulletrace.trajectory import lap_dir, load_lap, reference_state
from bulletrace.vision.attention.encoder import AttentionEncoder
from bulletrace.vision.attention.net import model_from_checkpoint
from bulletrace.vision.gate_net import (
    gate_errors,
    gate_net_from_checkpoint,
    read_gate_net_checkpoint,
    resize_frame,
    train_gate_net,
)

FEATURES = ("encoder", "map", "moments", "context")
"""Feature sets scored: the paper's 475 encoder features, the pooled map (479), only the map's
soft-argmax (centroid and spread, 4), the context alone (each but the last with the context)."""


@dataclass
class ProbeConfig:
    """Frames per lap, offset range (m), laps per split, image size (px), fit settings."""

    frames_per_lap: int = 100
    offset_m: float = 0.8
    laps_per_split: int = 18
    width: int = 400
    height: int = 300
    epochs: int = 200
    seed: int = 0
    gate_hw: tuple[int, int] = (60, 80)  # GateNet's input (h, w) px: the frames are area-resized to it
    lead_s: float = 0.0  # s: poses also from this long before each lap (the flights' lead-in is 0.5 s)
    tilt_deg: float = 0.0  # attitude turned by a random rotation of up to this angle (° per axis, body frame)


def probe_frames(attention: str | None, cfg: ProbeConfig, track: str = "flat",
                 progress: bool = True, laps_dir: str | None = None,
                 laps: dict[str, list[str]] | None = None) -> dict[str, dict[str, np.ndarray]]:
    """Per split: ``encoder`` (N, 475), ``map`` (N, 479) features, ``context`` (N, 12) = the
    reference's rotation matrix and velocity, ``offset`` (N, 3) body-frame offsets (m); and the
    gate targets: ``gate`` (N, 3) the next gate's centre in the body frame of the rendered pose
    (m; next gate: the race's progress on the lap, :func:`bulletrace.sim.race.next_gate_at`),
    ``visible`` (N,) whether that centre is in the image, ``pixels`` (N, h, w, 3) uint8 the frame
    resized for GateNet (:mod:`bulletrace.vision.gate_net`, ``cfg.gate_hw``). ``laps``: split ->
    lap names (default ``cfg.laps_per_split`` of each, ``train_00``…, ``test_00``…).
    """
    rng = np.random.default_rng(cfg.seed)
    tr = load_track(track)
    # attention None: no attention features (the gate probe's GateNet and context only, much faster)
    model = model_from_checkpoint(attention) if attention is not None else None
    encoders = {mode: AttentionEncoder(model, features=mode) for mode in ("encoder", "map")} if model else {}
    out: dict[str, dict[str, np.ndarray]] = {}
    with World(tr, WorldConfig(camera=CameraConfig(width=cfg.width, height=cfg.height))) as world:
        wanted = laps or {split: [f"{split}_{i:02d}" for i in range(cfg.laps_per_split)] for split in ("train", "test")}
        for split, names in wanted.items():
            rows: dict[str, list[Any]] = {"encoder": [], "map": [], "context": [], "offset": [], "gate": [],
                                     "visible": [], "pixels": []}
            for lap_name in tqdm(names, desc=f"probe {split} laps", disable=not progress):
                lap = load_lap(lap_dir(track, laps_dir) / f"{lap_name}.csv", tr)
                for t in rng.uniform(lap.t0 - cfg.lead_s, lap.t_end, cfg.frames_per_lap):
                    x = reference_state(lap, float(t))
                    d = rng.uniform(-cfg.offset_m, cfg.offset_m, 3)
                    if cfg.tilt_deg > 0:  # a flown attitude is not the reference's
                        x[3:7] = quat_mul(x[3:7], quat_exp(np.radians(rng.uniform(-cfg.tilt_deg, cfg.tilt_deg, 3))))
                    gate = int(next_gate_at(lap.gate_times, float(t), tr.n_gates))
                    offset = quat_to_rot(x[3:7]).T @ d
                    frame = _gate_row(rows, world, tr, gate, x[:3] + d, x[3:7], x[7:10], offset, cfg.gate_hw)
                    for mode, enc in encoders.items():
                        rows[mode].append(enc(frame[None])[0])
            out[split] = _as_arrays(rows)
    return out


def _gate_row(rows: dict[str, list[Any]], world: Any, track: Any, gate: int, p: np.ndarray, q: np.ndarray,
              v: np.ndarray, offset: np.ndarray, gate_hw: tuple[int, int]) -> np.ndarray:
    """Render the pose (p world m, q wxyz) and append one row: ``context`` (rotation, velocity v),
    ``offset`` (body m), the next gate's centre in the body frame, whether it is in view, the
    frame resized for GateNet. Returns the full frame (for the attention features).
    """
    frame, cam = world.render_pose(p, q), world.require_camera()
    rows["context"].append(np.concatenate([quat_to_rot(q).ravel(), v]))
    rows["offset"].append(offset)
    rows["gate"].append(gate_centre_body(track, np.array([gate]), p[None], q[None])[0])
    centre = np.asarray(track.spec.gates[gate].position, dtype=float)[None]
    rows["visible"].append(bool(cam.in_view(centre, p, q)[0]))
    rows["pixels"].append(resize_frame(frame, gate_hw))
    return frame


def _as_arrays(rows: dict[str, list[Any]]) -> dict[str, np.ndarray]:
    """The rows as arrays: float32 features (empty attention lists dropped), bool ``visible``, uint8 ``pixels``."""
    out = {k: np.asarray(v, dtype=np.float32) for k, v in rows.items()
           if k not in ("visible", "pixels") and (v or k not in ("encoder", "map"))}
    out["visible"] = np.asarray(rows["visible"], dtype=bool)
    out["pixels"] = np.asarray(rows["pixels"], dtype=np.uint8)
    return out


def fit_r2(x_train: np.ndarray, y_train: np.ndarray, x_test: np.ndarray, y_test: np.ndarray,
           epochs: int = 200, seed: int = 0, holdout: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """(test R², train R²) per output of a 2×128 MLP (Adam 1e-3, weight decay 1e-4, batch 128)
    fitted to standardised inputs; the weights kept are those of the epoch with the lowest
    error on the last ``holdout`` of the training rows (early stopping: few samples, many inputs).
    """
    p_test, p_train, n_fit = fit_predict(x_train, y_train, x_test, epochs, seed, holdout)

    def r2(p, y):
        return 1 - ((p - y) ** 2).mean(0) / y.var(0)

    return r2(p_test, y_test), r2(p_train, y_train[:n_fit])


def fit_predict(x_train: np.ndarray, y_train: np.ndarray, x_test: np.ndarray, epochs: int = 200, seed: int = 0,
                holdout: float = 0.2) -> tuple[np.ndarray, np.ndarray, int]:
    """(test predictions, predictions on the fitted training rows, how many were fitted) of the
    MLP :func:`fit_r2` describes.
    """
    import copy

    g = torch.Generator().manual_seed(seed)
    mu, sd = x_train.mean(0), x_train.std(0) + 1e-6
    a = torch.tensor((x_train - mu) / sd, dtype=torch.float32)
    b = torch.tensor((x_test - mu) / sd, dtype=torch.float32)
    ya = torch.tensor(y_train, dtype=torch.float32)
    n_fit = len(a) - int(round(holdout * len(a))) if holdout > 0 else len(a)
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(a.shape[1], 128), torch.nn.ReLU(), torch.nn.Linear(128, 128),
                              torch.nn.ReLU(), torch.nn.Linear(128, y_train.shape[1]))
    opt = torch.optim.Adam(net.parameters(), 1e-3, weight_decay=1e-4)
    best, best_state = np.inf, copy.deepcopy(net.state_dict())
    for _ in range(epochs):
        perm = torch.randperm(n_fit, generator=g)
        for j in range(0, n_fit, 128):
            idx = perm[j:j + 128]
            opt.zero_grad()
            torch.nn.functional.mse_loss(net(a[idx]), ya[idx]).backward()
            opt.step()
        if n_fit < len(a):
            with torch.no_grad():
                err = float(torch.nn.functional.mse_loss(net(a[n_fit:]), ya[n_fit:]))
            if err < best:
                best, best_state = err, copy.deepcopy(net.state_dict())
    if n_fit < len(a):
        net.load_state_dict(best_state)
    with torch.no_grad():
        return net(b).numpy(), net(a[:n_fit]).numpy(), n_fit


def position_probe(attention: str, cfg: ProbeConfig | None = None, track: str = "flat",
                   progress: bool = True, laps_dir: str | None = None,
                   data: dict[str, dict[str, np.ndarray]] | None = None) -> dict[str, Any]:
    """R² of the body-frame offset per axis, on test laps (and the fit's on training laps), for
    the paper's encoder features, the map features (each with the context) and the context alone
    (``data``: :func:`probe_frames`'s, rendered here when None).
    """
    cfg = cfg or ProbeConfig()
    data = data if data is not None else probe_frames(attention, cfg, track, progress, laps_dir)
    _add_moments(data)
    tr, te = data["train"], data["test"]
    result: dict[str, Any] = {"config": cfg.__dict__, "frames": {k: len(v["offset"]) for k, v in data.items()},
                              "features": {}}
    for name in FEATURES:
        if name == "context":
            xa, xb = tr["context"], te["context"]
        else:
            xa, xb = np.hstack([tr[name], tr["context"]]), np.hstack([te[name], te["context"]])
        test, train = fit_r2(xa, tr["offset"], xb, te["offset"], cfg.epochs, cfg.seed)
        result["features"][name] = {"test_r2": [round(float(v), 3) for v in test],
                                    "train_r2": [round(float(v), 3) for v in train]}
    return result


def _add_moments(data: dict[str, dict[str, np.ndarray]]) -> None:
    for d in data.values():
        if "map" in d:
            d["moments"] = d["map"][:, -4:]  # the map's soft-argmax centroid and spread


def gate_probe(data: dict[str, dict[str, np.ndarray]], cfg: ProbeConfig | None = None, cnn_epochs: int = 40,
               progress: bool = True, out_of_view_weight: float = 1.0) -> dict[str, Any]:
    """How well each feature set measures the next gate's centre (body frame), in the ladder's terms
    (:func:`bulletrace.vision.gate_net.gate_errors`: relative range and bearing errors) on the test
    laps, over all frames and over those where the gate is in view; ``cnn`` is GateNet trained on
    the training frames' pixels (the ceiling). ``data``: :func:`probe_frames`'s.
    """
    cfg = cfg or ProbeConfig()
    _add_moments(data)
    tr, te = data["train"], data["test"]
    cam = CameraModel()
    result: dict[str, Any] = {"config": dict(cfg.__dict__),
                              "visible_share": {k: float(np.mean(v["visible"])) for k, v in data.items()},
                              "features": {}}

    def score(pred: np.ndarray) -> dict[str, Any]:
        vis = te["visible"]
        return {"all": gate_errors(pred, te["gate"]), "visible": gate_errors(pred[vis], te["gate"][vis])}

    for name in [f for f in FEATURES if f in tr]:
        xa = tr["context"] if name == "context" else np.hstack([tr[name], tr["context"]])
        xb = te["context"] if name == "context" else np.hstack([te[name], te["context"]])
        result["features"][name] = score(fit_predict(xa, tr["gate"], xb, cfg.epochs, cfg.seed)[0])
    cam_t = (tr["gate"] - cam.mount) @ cam.R_body_cam  # body -> OpenCV camera frame
    bar = tqdm(total=cnn_epochs, desc="GateNet", disable=not progress)
    weight = np.where(tr["visible"], 1.0, out_of_view_weight)  # rows whose gate the pixels cannot show
    net, log = train_gate_net(tr["pixels"], cam_t, epochs=cnn_epochs, seed=cfg.seed, sample_weight=weight,
                              progress=lambda e: (bar.update(1), bar.set_postfix(val=f"{e['val_loss']:.4f}")))
    bar.close()
    pred = net.measure(te["pixels"]) @ cam.R_body_cam.T + cam.mount
    result["features"]["cnn"] = {**score(pred), "best_val_loss": log["best_val_loss"],
                                 "out_of_view_weight": out_of_view_weight}
    result["gate_net"] = net
    return result


def add_frames(data: dict[str, dict[str, np.ndarray]], more: dict[str, np.ndarray], split: str = "train") -> None:
    """Append another track's frames (a :func:`probe_frames` split) to ``data[split]``, key by key."""
    mine = data[split]
    missing = set(mine) ^ set(more)
    if missing:
        raise ValueError(f"frames to add differ in {sorted(missing)} (probe both with or without attention)")
    for k in mine:
        mine[k] = np.concatenate([mine[k], more[k]])


def flight_frames(folders: list[str], cfg: ProbeConfig, track: str = "flat", split: str = "train", every: int = 2,
                  progress: bool = True) -> dict[str, np.ndarray]:
    """GateNet's training frames at the states closed-loop flights visited (the front end's own
    DAgger): every ``every``-th recorded state of the ``split`` flights in the evaluation folders
    (``<folder>/flights``), rendered on the track each folder flew (its ``config.json``; ``track``
    where it names none), with the next gate's centre (body frame) and whether it is in view; keys
    as :func:`probe_frames`' ``context``, ``offset`` (zeros), ``gate``, ``visible``, ``pixels``.
    """
    rows: dict[str, list[Any]] = {"context": [], "offset": [], "gate": [], "visible": [], "pixels": []}
    by_track: dict[str, list[Path]] = {}
    for folder in folders:
        ds = EpisodeDataset(Path(folder) / "flights")
        config = Path(folder) / "config.json"
        flown = json.loads(config.read_text()).get("config", {}).get("track", track) if config.exists() else track
        by_track.setdefault(str(flown), []).extend(
            ds.path(n) for n, r in sorted(ds.index.items()) if r.get("split") == split)
    if not any(by_track.values()):
        raise ValueError(f"no {split} flights in {', '.join(folders)} (evaluation folders written by fly)")
    bar = tqdm(total=sum(len(v) for v in by_track.values()), desc=f"flight frames ({split})", disable=not progress)
    for name, episodes in by_track.items():
        tr = load_track(name)
        with World(tr, WorldConfig(camera=CameraConfig(width=cfg.width, height=cfg.height))) as world:
            for path in episodes:
                ep, _ = read_episode(path, frames=False)
                gates = next_gate_at(ep.events.get("gate_times", []), ep.t, tr.n_gates)
                for i in range(0, len(ep.t), every):
                    x = ep.state[i]
                    _gate_row(rows, world, tr, int(gates[i]), x[:3], x[3:7], x[7:10], np.zeros(3), cfg.gate_hw)
                bar.update(1)
    bar.close()
    return _as_arrays(rows)


def score_gate_net(gate_net: str | Path, cfg: ProbeConfig, track: str = "flat", laps_dir: str | None = None,
                   progress: bool = True) -> dict[str, Any]:
    """A trained GateNet's errors (:func:`bulletrace.vision.gate_net.gate_errors`) on fresh test-lap
    frames rendered at ``cfg.width`` × ``cfg.height`` and area-resized to its input: ``all`` frames
    and those with the gate ``visible``; no training. How a GateNet fares at another render size.
    """
    net = gate_net_from_checkpoint(read_gate_net_checkpoint(gate_net), str(gate_net))
    cfg = ProbeConfig(**{**cfg.__dict__, "gate_hw": tuple(net.hw)})
    laps = {"test": [f"test_{i:02d}" for i in range(cfg.laps_per_split)]}
    data = probe_frames(None, cfg, track, progress=progress, laps_dir=laps_dir, laps=laps)["test"]
    cam = CameraModel()
    body = net.measure(data["pixels"]) @ cam.R_body_cam.T + cam.mount
    vis = data["visible"]
    return {"gate_net": str(gate_net), "config": dict(cfg.__dict__), "all": gate_errors(body, data["gate"]),
            "visible": gate_errors(body[vis], data["gate"][vis]) if vis.any() else None,
            "visible_share": float(vis.mean())}
