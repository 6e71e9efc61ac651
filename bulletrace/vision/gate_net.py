"""GateNet (ours): the next gate's centre measured from one FPV frame.

A small CNN regresses, from a 60×80 RGB frame, the centre of the gate the drone must pass next
in the OpenCV camera frame (x right, y down, z forward) as a unit bearing and the log of its
range (m). It is what the privileged ladder's ``gate10`` rung asks a front end to deliver
(:mod:`bulletrace.control.privileged`); the probe trains it as the ceiling of what pixels carry
(:mod:`bulletrace.evaluation.probe`). Which gate is "next" is the race's progress: the labels
come from the simulator (training only); the network must tell it from the image alone.
"""

from __future__ import annotations

import copy
from typing import Any

import cv2
import numpy as np
import torch
from torch import nn

from bulletrace.files import (
    CheckpointError,
    content_sha256,
    load_checkpoint_object,
    verify_checkpoint,
    write_bytes_atomic,
)

INPUT_HW: tuple[int, int] = (60, 80)


def resize_frame(frame: np.ndarray, hw: tuple[int, int] = INPUT_HW) -> np.ndarray:
    """An (H, W, 3) uint8 frame area-averaged to ``hw`` (h, w)."""
    return cv2.resize(np.ascontiguousarray(frame), (hw[1], hw[0]), interpolation=cv2.INTER_AREA)


def encode_targets(centre_cam: np.ndarray) -> np.ndarray:
    """(N, 4) float32 = unit bearing (3) and log range (m) of camera-frame centres (N, 3)."""
    r = np.linalg.norm(centre_cam, axis=1, keepdims=True)
    return np.hstack([centre_cam / np.maximum(r, 1e-6), np.log(np.maximum(r, 1e-3))]).astype(np.float32)


def decode_targets(out: np.ndarray) -> np.ndarray:
    """Camera-frame centres (N, 3) m from network outputs (N, 4) (the bearing renormalised)."""
    out = np.asarray(out, dtype=float)
    b = out[:, :3] / np.maximum(np.linalg.norm(out[:, :3], axis=1, keepdims=True), 1e-6)
    return b * np.exp(out[:, 3:4])


class GateNet(nn.Module):
    """Conv 16-32-64-64 (stride 2), a 256-unit layer, 4 outputs (see :func:`encode_targets`)."""

    def __init__(self, hw: tuple[int, int] = INPUT_HW):
        super().__init__()
        self.hw = tuple(hw)
        chans, layers, c_in = (16, 32, 64, 64), [], 3
        for c in chans:
            layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1), nn.BatchNorm2d(c), nn.ReLU()]
            c_in = c
        self.conv = nn.Sequential(*layers)
        with torch.no_grad():
            n = self.conv(torch.zeros(1, 3, *self.hw)).numel()
        self.head = nn.Sequential(nn.Flatten(), nn.Dropout(0.2), nn.Linear(n, 256), nn.ReLU(), nn.Linear(256, 4))

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """``frames`` (B, h, w, 3) uint8 -> (B, 4)."""
        x = frames.permute(0, 3, 1, 2).float() / 255.0 - 0.5
        return self.head(self.conv(x))

    def measure(self, frames: np.ndarray) -> np.ndarray:
        """Camera-frame centres (B, 3) m for frames (B, h, w, 3) uint8 at the input size."""
        self.eval()
        with torch.inference_mode():
            return decode_targets(self(torch.from_numpy(np.ascontiguousarray(frames))).numpy())


def train_gate_net(frames: np.ndarray, centre_cam: np.ndarray, epochs: int = 40, seed: int = 0,
                   holdout: float = 0.15, batch: int = 64, lr: float = 1e-3, progress: Any = None,
                   sample_weight: np.ndarray | None = None) -> tuple[GateNet, dict[str, Any]]:
    """Fit GateNet to frames (N, h, w, 3) uint8 and their camera-frame centres (N, 3); keeps the
    epoch with the lowest loss on the last ``holdout`` of the rows. ``sample_weight`` (N,) weighs
    each row's loss (e.g. less where the gate is out of view). Returns (net, log).
    """
    torch.manual_seed(seed)
    g = torch.Generator().manual_seed(seed)
    x = torch.from_numpy(np.ascontiguousarray(frames))
    y = torch.from_numpy(encode_targets(centre_cam))
    w = torch.from_numpy(np.ones(len(x), np.float32) if sample_weight is None
                         else np.asarray(sample_weight, np.float32))[:, None]
    n_fit = len(x) - int(round(holdout * len(x)))
    net = GateNet(tuple(frames.shape[1:3]))
    opt = torch.optim.Adam(net.parameters(), lr, weight_decay=1e-4)
    weights = torch.tensor([1.0, 1.0, 1.0, 0.5])  # bearing components and log range on one scale
    best, best_state, log = np.inf, copy.deepcopy(net.state_dict()), []
    for epoch in range(epochs):
        net.train()
        perm = torch.randperm(n_fit, generator=g)
        total = 0.0
        for j in range(0, n_fit, batch):
            idx = perm[j:j + batch]
            xb = x[idx]
            if torch.rand(1, generator=g).item() < 0.5:  # brightness jitter: the detector must not key on shading
                xb = (xb.float() * (0.8 + 0.4 * torch.rand(len(idx), 1, 1, 1, generator=g))).clamp(0, 255).byte()
            opt.zero_grad()
            loss = ((net(xb) - y[idx]) ** 2 * weights * w[idx]).sum() / (4 * w[idx].sum().clamp(min=1e-6))
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        net.eval()
        with torch.no_grad():
            err = (net(x[n_fit:]) - y[n_fit:]) ** 2 * weights * w[n_fit:]
            val = float(err.sum() / (4 * w[n_fit:].sum().clamp(min=1e-6))) if n_fit < len(x) else total / n_fit
        log.append({"epoch": epoch + 1, "train_loss": total / n_fit, "val_loss": val})
        if val < best:
            best, best_state = val, copy.deepcopy(net.state_dict())
        if progress is not None:
            progress(log[-1])
    net.load_state_dict(best_state)
    return net.eval(), {"epochs": log, "best_val_loss": best}


def gate_errors(pred: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """The ladder's terms for centre estimates (N, 3) vs the truth (same frame): RMS relative
    range error, RMS bearing error (degrees), and their medians.
    """
    rp, rt = np.linalg.norm(pred, axis=1), np.linalg.norm(true, axis=1)
    rel = (rp - rt) / np.maximum(rt, 1e-6)
    cosang = np.sum(pred * true, axis=1) / np.maximum(rp * rt, 1e-9)
    ang = np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0)))
    return {"range_rms": float(np.sqrt(np.mean(rel ** 2))), "range_median_abs": float(np.median(np.abs(rel))),
            "bearing_rms_deg": float(np.sqrt(np.mean(ang ** 2))), "bearing_median_deg": float(np.median(ang)),
            "n": int(len(rel))}


GATE_NET_FORMAT = 1


def gate_net_checkpoint(net: GateNet, info: dict[str, Any] | None = None) -> dict[str, Any]:
    """The checkpoint dict of ``net`` with its content sha256 (a controller can embed it)."""
    ckpt = {"format_version": GATE_NET_FORMAT, "kind": "gate_net", "hw": list(net.hw),
            "state_dict": {k: v.detach().cpu() for k, v in net.state_dict().items()}, "info": dict(info or {})}
    ckpt["sha256"] = content_sha256(ckpt)
    return ckpt


def gate_net_from_checkpoint(ckpt: Any, where: str = "<gate net>") -> GateNet:
    """A GateNet from a checkpoint dict; ValueError naming ``where`` when it is not one, or its
    content does not match its checksum, or a weight is not finite.
    """
    if not isinstance(ckpt, dict) or ckpt.get("kind") != "gate_net" or "sha256" not in ckpt:
        raise CheckpointError(where, "not a GateNet checkpoint (expected kind 'gate_net' with a sha256)")
    verify_checkpoint(ckpt, where, lambda c: content_sha256({k: v for k, v in c.items() if k != "sha256"}),
                      "a GateNet checkpoint")
    net = GateNet(tuple(ckpt["hw"]))
    net.load_state_dict(ckpt["state_dict"])
    return net.eval()


def save_gate_net(path: Any, net: GateNet, info: dict[str, Any] | None = None) -> Any:
    """Write ``net`` atomically with a content sha256 (checked by :func:`load_gate_net`)."""
    import io
    from pathlib import Path


    buf = io.BytesIO()
    torch.save(gate_net_checkpoint(net, info), buf)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return write_bytes_atomic(path, buf.getvalue())


def read_gate_net_checkpoint(path: Any) -> dict[str, Any]:
    """The checked checkpoint dict of a GateNet file (see :func:`gate_net_from_checkpoint`)."""
    ckpt, _ = load_checkpoint_object(path, "a GateNet checkpoint .pt")
    gate_net_from_checkpoint(ckpt, str(path))
    return ckpt


def load_gate_net(path: Any) -> GateNet:
    """A GateNet from :func:`save_gate_net`'s file (checked as :func:`gate_net_from_checkpoint`)."""
    return gate_net_from_checkpoint(read_gate_net_checkpoint(path), str(path))


def camera_settings(path: Any, rate_hz: float = 25.0) -> dict[str, Any]:
    """The camera a GateNet checkpoint's frames came from (``width``, ``height`` px, from the probe
    that trained it; default 160×120) at ``rate_hz`` (the network's rate: a fresh frame each tick).
    ``path``: a GateNet file, or a checkpoint dict (a GateNet's, or a controller's that embeds one).
    """
    ckpt = path if isinstance(path, dict) else read_gate_net_checkpoint(path)
    ckpt = ckpt.get("gate_net", ckpt)
    info = ckpt.get("info") or {}
    probe = info.get("probe") or {}
    return {"width": int(probe.get("width", 160)), "height": int(probe.get("height", 120)), "camera_hz": float(rate_hz)}
