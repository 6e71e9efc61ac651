"""Front ends the rollout runs on every rendered frame (see :class:`bulletrace.types.FrontEnd`).

Each turns one FPV frame into the fixed-shape arrays a controller branch reads:

- :class:`TracksFrontEnd`: the VINS-Mono-style tracker, then exactly 40 tracks sampled with
  the episode's generator: ``tracks`` (40, 5) float32 (x_n, y_n, vx_n, vy_n, count term;
  normalised image coordinates), ``tracks_valid`` () bool (False: no features at all),
  ``n_tracks`` () int (features tracked before sampling).
- :class:`AttentionFrontEnd`: a frozen attention network's encoder: ``attention`` (475,)
  float32 (the layer-2 channel mean at 19×25).
- :class:`ImageFrontEnd`: the frame resized for the image baseline: ``image`` (h, w, 3) uint8.
- :class:`GateFrontEnd` (ours): GateNet's measurement of the next gate: ``gate`` (3,) float32, its
  centre in the body frame (m), and ``gate_visible`` () bool (the measured centre lies in the image),
  read by a controller trained on a ladder rung in place of the simulated measurement.
- :class:`CombinedFrontEnd` (ours): a branch's front end and GateNet on the same frame, their
  outputs side by side (a visual branch trained on a gate rung, flying on the camera).

:func:`make_front_end` builds the one a branch needs. The outputs are recorded per frame in
the episode, which is what DAgger trains on (no full frames needed).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from bulletrace.sim.camera_model import CameraModel
from bulletrace.types import BRANCHES
from bulletrace.vision.features import FeatureTracker, TrackerConfig, sample_tracks

N_TRACKS = 40


class TracksFrontEnd:
    """Feature tracks, 40 per frame (sampled without replacement, or padded with replacement)."""

    name = "tracks"

    def __init__(self, K: np.ndarray, n: int = N_TRACKS, config: TrackerConfig | None = None):
        self.tracker = FeatureTracker(K, config=config)
        self.n = int(n)
        self._rng = np.random.default_rng(0)

    def reset(self, rng: np.random.Generator) -> None:
        """Start a flight: the tracker forgets its features; ``rng`` samples the 40 tracks."""
        self.tracker.reset()
        self._rng = rng

    def __call__(self, image: np.ndarray, t: float) -> dict[str, np.ndarray]:
        """Track features into the frame taken at ``t`` (s): ``tracks``, ``tracks_valid``, ``n_tracks``."""
        res = self.tracker.track(image, float(t))
        sample, valid = sample_tracks(res.tracks, self.n, rng=self._rng)
        return {"tracks": sample, "tracks_valid": np.array(valid), "n_tracks": np.array(len(res.tracks))}


class AttentionFrontEnd:
    """475 attention features per frame from a frozen :class:`AttentionEncoder`."""

    name = "attention"

    def __init__(self, encoder: Any):
        self.encoder = encoder

    @classmethod
    def from_checkpoint(cls, checkpoint: str | Path | dict[str, Any], features: str = "encoder",
                        runtime: str = "auto") -> AttentionFrontEnd:
        """The front end of an attention checkpoint (path or dict) with ``features`` encoder or map,
        the encoder run by ``runtime`` (:class:`AttentionEncoder`).
        """
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.vision.attention.encoder import AttentionEncoder

        return cls(AttentionEncoder.from_checkpoint(checkpoint, features=features, runtime=runtime))

    def reset(self, rng: np.random.Generator) -> None:
        """Nothing to reset (the encoder keeps no state)."""
        pass

    def __call__(self, image: np.ndarray, t: float) -> dict[str, np.ndarray]:
        """The frame's ``attention`` features."""
        return {"attention": self.encoder(image[None])[0].astype(np.float32)}


class ImageFrontEnd:
    """The frame resized (antialiased bilinear) to ``size`` = (h, w) for the image baseline."""

    name = "image"

    def __init__(self, size: tuple[int, int]):
        self.size = (int(size[0]), int(size[1]))

    def reset(self, rng: np.random.Generator) -> None:
        """Nothing to reset."""
        pass

    def __call__(self, image: np.ndarray, t: float) -> dict[str, np.ndarray]:
        """The frame resized for the image branch: ``image``."""
        import cv2

        h, w = self.size
        if image.shape[:2] == (h, w):
            return {"image": np.array(image, dtype=np.uint8)}
        return {"image": cv2.resize(np.asarray(image), (w, h), interpolation=cv2.INTER_AREA)}


class GateFrontEnd:
    """GateNet on each frame (resized to its input), its camera-frame centre turned to the body frame."""

    name = "gate"

    def __init__(self, net: Any, camera: Any = None):

        self.net = net
        self.camera = camera if camera is not None else CameraModel()

    def reset(self, rng: np.random.Generator) -> None:
        """Nothing to reset (GateNet keeps no state)."""
        pass

    def __call__(self, image: np.ndarray, t: float) -> dict[str, np.ndarray]:
        """GateNet's ``gate`` (body frame, m) and whether its measured centre is in the image."""
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.vision.gate_net import resize_frame

        cam = self.camera
        c_cam = self.net.measure(resize_frame(np.asarray(image), self.net.hw)[None])[0]
        z = c_cam[2]
        u, v = cam.K[0, 0] * c_cam[0] / z + cam.K[0, 2], cam.K[1, 1] * c_cam[1] / z + cam.K[1, 2]
        visible = bool(z > cam.cfg.near and cam.in_image(np.array([[u, v]]))[0])
        return {"gate": (cam.R_body_cam @ c_cam + cam.mount).astype(np.float32), "gate_visible": np.array(visible)}


class CombinedFrontEnd:
    """A visual branch's front end and a :class:`GateFrontEnd` on each frame; one dict of both outputs."""

    def __init__(self, branch: Any, gate: GateFrontEnd):
        self.branch, self.gate = branch, gate
        self.name = f"{branch.name}+gate"

    def reset(self, rng: np.random.Generator) -> None:
        """Reset both front ends."""
        self.branch.reset(rng)
        self.gate.reset(rng)

    def __call__(self, image: np.ndarray, t: float) -> dict[str, np.ndarray]:
        """Both front ends' outputs for the frame taken at ``t`` (s)."""
        return {**self.branch(image, t), **self.gate(image, t)}


def make_front_end(branch: str, K: np.ndarray, attention: Any = None,
                   image_size: tuple[int, int] = (60, 80),
                   attention_features: str = "encoder", attention_runtime: str = "auto"
                   ) -> TracksFrontEnd | AttentionFrontEnd | ImageFrontEnd | None:
    """The front end of a controller branch (``none`` has none).

    Args:
        branch: ``tracks``, ``attention``, ``image`` or ``none``.
        K: the camera intrinsics of the frames it will see (tracks).
        attention: an attention checkpoint (path or dict) or an :class:`AttentionEncoder` (attention).
        image_size: (h, w) of the image baseline's input.
        attention_features: ``encoder`` or ``map`` (see
            :data:`bulletrace.vision.attention.net.ATTENTION_FEATURES`).
        attention_runtime: where the attention encoder runs when built here from a checkpoint
            (:data:`bulletrace.vision.inference.RUNTIMES`).
    """
    if branch == "none":
        return None
    if branch == "tracks":
        return TracksFrontEnd(K)
    if branch == "image":
        return ImageFrontEnd(image_size)
    if branch == "attention":
        if attention is None:
            raise ValueError("the attention front end needs an attention checkpoint")
        if isinstance(attention, (str, Path, dict)):
            return AttentionFrontEnd.from_checkpoint(attention, attention_features, attention_runtime)
        return AttentionFrontEnd(attention)

    raise ValueError(f"unknown branch {branch!r}: expected one of {', '.join(BRANCHES)}")
