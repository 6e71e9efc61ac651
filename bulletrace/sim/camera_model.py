"""The FPV camera's configuration and geometry (no rendering): intrinsics, mount, projection.

Image geometry follows OpenCV: camera frame x right, y down, z forward; pixel (0, 0)'s
centre is at (0, 0); square pixels. Rendering is :class:`bulletrace.sim.camera.Camera`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from bulletrace.config import MAX_IMAGE_SIDE, MIN_IMAGE_SIDE, ConfigError
from bulletrace.geometry import quat_to_rot


@dataclass
class CameraConfig:
    """FPV camera. Defaults: the paper's camera at the networks' 400×300."""

    width: int = 400  # px
    height: int = 300  # px
    hfov_deg: float = 80.0  # horizontal field of view
    uptilt_deg: float = 25.0  # optical axis pitched up from body x
    mount: tuple[float, float, float] = (0.2, 0.0, 0.1)  # m, body frame
    near: float = 0.05  # m
    far: float = 120.0  # m
    renderer: Literal["tiny", "opengl"] = "tiny"  # opengl = hardware (EGL) when available
    sky: bool = True  # paint the background as a horizon-to-zenith gradient (no texture)
    # How the floor and walls are drawn. "warp": not PyBullet bodies; each is painted by an
    # exact perspective warp of its texture with TinyRenderer's shading behind whatever the
    # renderer drew (the same image, a third of the time). "pybullet": bodies drawn by the
    # renderer. The hardware renderer and a GUI client always use "pybullet".
    room: Literal["warp", "pybullet"] = "warp"

    def validate(self, source: str, prefix: str) -> None:
        """ConfigError naming ``source`` and the field for the first setting out of range."""
        if not (MIN_IMAGE_SIDE <= self.width <= MAX_IMAGE_SIDE and MIN_IMAGE_SIDE <= self.height <= MAX_IMAGE_SIDE):
            raise ConfigError(source, prefix + "width/height",
                              f"image sides in [{MIN_IMAGE_SIDE}, {MAX_IMAGE_SIDE}] px", (self.width, self.height))
        if not 1.0 < self.hfov_deg < 179.0:
            raise ConfigError(source, prefix + "hfov_deg", "a field of view in (1, 179) degrees", self.hfov_deg)
        if not 0 < self.near < self.far:
            raise ConfigError(source, prefix + "near", "0 < near < far", (self.near, self.far))
        if self.room not in ("warp", "pybullet"):
            raise ConfigError(source, prefix + "room", "'warp' or 'pybullet'", self.room)
        if self.renderer not in ("tiny", "opengl"):
            raise ConfigError(source, prefix + "renderer", "'tiny' or 'opengl'", self.renderer)
        if not (math.isfinite(self.uptilt_deg) and all(math.isfinite(m) for m in self.mount)):
            raise ConfigError(source, prefix + "uptilt_deg/mount", "finite numbers", (self.uptilt_deg, self.mount))

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view implied by the horizontal one and the aspect ratio."""
        return math.degrees(2 * math.atan(math.tan(math.radians(self.hfov_deg) / 2) * self.height / self.width))


def intrinsics(width: int, height: int, hfov_deg: float) -> np.ndarray:
    """OpenCV camera matrix for square pixels; pixel centres at integer coordinates."""
    f = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    return np.array([[f, 0.0, width / 2 - 0.5], [0.0, f, height / 2 - 0.5], [0.0, 0.0, 1.0]])


@functools.lru_cache(maxsize=1)
def default_camera_model() -> CameraModel:
    """The default FPV camera's geometry, made once (read-only: do not change its attributes)."""
    return CameraModel()


class CameraModel:
    """The FPV camera's geometry (no rendering): intrinsics, mount and projection.

    Usable without a PyBullet client, e.g. to project gaze targets along a lap.
    """

    def __init__(self, config: CameraConfig | None = None):
        self.cfg = config or CameraConfig()
        c = self.cfg
        self.K = intrinsics(c.width, c.height, c.hfov_deg)
        t = math.radians(c.uptilt_deg)
        fwd, up = np.array([math.cos(t), 0.0, math.sin(t)]), np.array([-math.sin(t), 0.0, math.cos(t)])
        down = -up
        right = np.cross(down, fwd)
        self.R_body_cam = np.stack([right, down, fwd], axis=1)  # OpenCV camera -> body
        # OpenGL camera axes (x right, y up, z backward) -> body.
        self._R_body_gl = np.stack([right, up, -fwd], axis=1)
        self.mount = np.asarray(c.mount, dtype=float)

    def pose(self, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera centre (world, m) and rotation OpenCV-camera -> world for body pose (p, q wxyz)."""
        r_wb = quat_to_rot(q)
        return np.asarray(p, dtype=float) + r_wb @ self.mount, r_wb @ self.R_body_cam

    def project(self, points_world: np.ndarray, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (N, 2) of world points (N, 3) and a mask of those in front of the camera."""
        centre, r_wc = self.pose(p, q)
        xc = (np.asarray(points_world, dtype=float).reshape(-1, 3) - centre) @ r_wc
        z = xc[:, 2]
        in_front = z > self.cfg.near
        zs = np.where(in_front, z, np.nan)
        uv = np.stack([self.K[0, 0] * xc[:, 0] / zs + self.K[0, 2], self.K[1, 1] * xc[:, 1] / zs + self.K[1, 2]], 1)
        return uv, in_front

    def in_view(self, points_world: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Mask (N,) of world points (N, 3) in front of the camera and inside the image at pose (p, q)."""
        uv, front = self.project(points_world, p, q)
        return front & self.in_image(uv)  # behind the camera uv is NaN: outside

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """Mask of pixel coordinates (N, 2) inside the image."""
        c = self.cfg
        return (uv[:, 0] >= -0.5) & (uv[:, 0] <= c.width - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= c.height - 0.5)
