"""The FPV camera: mounted on the body, tilted up, rolling with the drone.

Image geometry follows OpenCV: camera frame x right, y down, z forward; pixel (0, 0)'s
centre is at (0, 0). The intrinsics ``K`` come from the same horizontal field of
view and resolution that render the image, with square pixels, so a world point
projected with :meth:`Camera.project` lands where PyBullet draws it, to within half a
pixel: TinyRenderer samples its pixel (i, j) at the point (i - 0.5, j + 0.5) of ``K``
(:data:`bulletrace.room.TINY_PIXEL_OFFSET`), where a pixel-centre convention would use (i, j).
"""

from __future__ import annotations

import math
import pkgutil
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import pybullet as pb

from bulletrace.config import ConfigError
from bulletrace.geometry import quat_to_rot
from bulletrace.room import RoomFace, RoomPainter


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
        if self.width < 8 or self.height < 8:
            raise ConfigError(source, prefix + "width/height", "at least 8 px", (self.width, self.height))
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


def load_egl(client: int) -> bool:
    """Load PyBullet's EGL hardware renderer into ``client``; True on success.

    Must happen before bodies are created: the plugin only sees visual shapes made after it.
    """
    egl = pkgutil.get_loader("eglRenderer")
    if egl is None:
        return False
    return pb.loadPlugin(egl.get_filename(), "_eglRendererPlugin", physicsClientId=client) >= 0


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

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """Mask of pixel coordinates (N, 2) inside the image."""
        c = self.cfg
        return (uv[:, 0] >= -0.5) & (uv[:, 0] <= c.width - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= c.height - 0.5)


class Camera(CameraModel):
    """FPV camera rendering through PyBullet client ``client``."""

    def __init__(self, client: int, config: CameraConfig | None = None, hardware: bool = False,
                 room: Sequence[RoomFace] = ()):
        """``hardware``: the EGL plugin was loaded in ``client`` before the scene (see :func:`load_egl`).

        ``room``: faces to paint behind what the renderer draws (see :class:`RoomPainter`);
        they must not also exist as PyBullet bodies.
        """
        super().__init__(config)
        self.client = client
        c = self.cfg
        self.painter = RoomPainter(self, room) if room else None
        self.room_used = "warp" if room else "pybullet"  # who draws the floor and walls
        self._proj = pb.computeProjectionMatrixFOV(c.vfov_deg, c.width / c.height, c.near, c.far)
        self.renderer_used = self._pick_renderer(c.renderer, hardware)
        # Unit rays of every pixel in the camera frame, for the sky gradient.
        u, v = np.meshgrid(np.arange(c.width), np.arange(c.height))
        rays = np.stack([(u - self.K[0, 2]) / self.K[0, 0], (v - self.K[1, 2]) / self.K[1, 1],
                         np.ones_like(u, dtype=float)], axis=-1).reshape(-1, 3)
        self._rays = (rays / np.linalg.norm(rays, axis=1, keepdims=True)).astype(np.float32)
        elev = np.clip(np.linspace(-1.0, 1.0, 256), 0.0, 1.0) ** 0.5
        horizon, zenith = np.array([200, 215, 230.0]), np.array([70, 120, 190.0])
        self._sky_lut = (horizon + elev[:, None] * (zenith - horizon)).astype(np.uint8).reshape(1, 256, 3)

    def _pick_renderer(self, wanted: str, hardware: bool) -> str:
        if wanted == "tiny":
            return "tiny"
        if hardware or pb.getConnectionInfo(self.client).get("connectionMethod") == pb.GUI:
            return "opengl"
        warnings.warn("hardware renderer not available (no GUI, EGL plugin not loaded before the scene): "
                      "using TinyRenderer", RuntimeWarning, stacklevel=3)
        return "tiny"

    @property
    def _renderer_flag(self) -> int:
        return pb.ER_BULLET_HARDWARE_OPENGL if self.renderer_used == "opengl" else pb.ER_TINY_RENDERER

    def view_matrix(self, p: np.ndarray, q: np.ndarray) -> list[float]:
        """PyBullet (OpenGL, column-major) view matrix for body pose (p world m, q wxyz)."""
        r_wb = quat_to_rot(q)
        return self._view(np.asarray(p, dtype=float) + r_wb @ self.mount, r_wb)

    def _view(self, eye: np.ndarray, r_wb: np.ndarray) -> list[float]:
        r_wg = r_wb @ self._R_body_gl
        v = np.eye(4)
        v[:3, :3] = r_wg.T
        v[:3, 3] = -r_wg.T @ eye
        return v.T.ravel().tolist()

    def render(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """RGB image (H, W, 3) uint8 seen from body pose (p world m, q wxyz)."""
        c = self.cfg
        r_wb = quat_to_rot(q)
        eye = np.asarray(p, dtype=float) + r_wb @ self.mount
        # No light arguments: TinyRenderer's default light, which the room painter reproduces.
        _, _, rgba, depth, _ = pb.getCameraImage(
            c.width, c.height, self._view(eye, r_wb), self._proj, renderer=self._renderer_flag,
            flags=pb.ER_NO_SEGMENTATION_MASK, shadow=0, physicsClientId=self.client)
        rgb = cv2.cvtColor(np.asarray(rgba, dtype=np.uint8).reshape(c.height, c.width, 4), cv2.COLOR_RGBA2RGB)
        if c.sky or self.painter is not None:
            # Whole-image arithmetic in OpenCV: numpy's boolean indexing costs ~10x more here.
            bg = (np.asarray(depth).reshape(c.height, c.width) >= 1.0).view(np.uint8)  # far plane: nothing drawn
            r_wc = r_wb @ self.R_body_cam
            if c.sky:
                up = self._rays @ r_wc[2].astype(np.float32)  # sin(elevation)
                idx = cv2.convertScaleAbs(up.reshape(c.height, c.width), alpha=127.5, beta=127.5)
                sky = cv2.LUT(cv2.merge([idx, idx, idx]), self._sky_lut)
                cv2.copyTo(sky, bg, rgb)
            if self.painter is not None:
                self.painter.paint(rgb, bg, eye, r_wc)
        return rgb
