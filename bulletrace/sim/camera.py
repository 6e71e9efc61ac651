"""The FPV camera: mounted on the body, tilted up, rolling with the drone.

Image geometry follows OpenCV: camera frame x right, y down, z forward; pixel (0, 0)'s
centre is at (0, 0). The intrinsics ``K`` come from the same horizontal field of
view and resolution that render the image, with square pixels, so a world point
projected with :meth:`Camera.project` lands where PyBullet draws it, to within half a
pixel: TinyRenderer samples its pixel (i, j) at the point (i - 0.5, j + 0.5) of ``K``
(:data:`bulletrace.sim.room.TINY_PIXEL_OFFSET`), where a pixel-centre convention would use (i, j).
"""

from __future__ import annotations

import importlib.util
import warnings
from collections.abc import Sequence

import cv2
import numpy as np
import pybullet as pb

from bulletrace.geometry import quat_to_rot
from bulletrace.sim.camera_model import CameraConfig, CameraModel, intrinsics
from bulletrace.sim.room import RoomFace, RoomPainter

__all__ = ["Camera", "CameraConfig", "CameraModel", "intrinsics", "load_egl"]


def load_egl(client: int) -> bool:
    """Load PyBullet's EGL hardware renderer into ``client``; True on success.

    Must happen before bodies are created: the plugin only sees visual shapes made after it.
    """
    spec = importlib.util.find_spec("eglRenderer")
    if spec is None or spec.origin is None:
        return False
    return pb.loadPlugin(spec.origin, "_eglRendererPlugin", physicsClientId=client) >= 0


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

    @property
    def projection(self) -> list[float]:
        """The PyBullet (OpenGL, column-major) projection matrix every frame is rendered with."""
        return list(self._proj)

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
