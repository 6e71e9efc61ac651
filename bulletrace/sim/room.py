"""The room around the arena: a textured floor and four walls, open at the top.

The room is five flat faces bounding a convex box, so from inside it no face hides
another. It exists in one of two forms:

- as PyBullet bodies (:func:`build_room` with ``visuals=True``), drawn by the renderer;
- painted by the camera (:class:`RoomPainter`): TinyRenderer draws everything else and
  each face is warped into the pixels it left empty, with TinyRenderer's own texture
  layout, shading and texel sampling, so the image is the same at a third of the cost.

The floor always collides: its collision plane lies at the arena's floor height.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pybullet as pb

from bulletrace.sim.camera_model import CameraModel
from bulletrace.sim.textures import load_texture_rgb, texture_file
from bulletrace.sim.track import Track

# PyBullet maps a texture onto a GEOM_BOX as an atlas: each face shows one quarter-by-quarter
# block of the image. Per face (by its outward normal): (u0, v0) of its block as fractions of
# the image, and which box axis (with sign) runs along the block's columns and its rows.
# Measured from TinyRenderer's output with a texture that encodes its own texel coordinates;
# tests/test_camera.py checks the painted room against TinyRenderer's.
_BOX_ATLAS = {
    "+z": ((0.75, 0.75), ("+x", "+y")),
    "+x": ((0.00, 0.50), ("-z", "+y")),
    "-x": ((0.50, 0.75), ("+y", "-z")),
    "+y": ((0.00, 0.75), ("+x", "-z")),
    "-y": ((0.25, 0.50), ("+x", "+z")),
}
# TinyRenderer's lighting in PyBullet when getCameraImage gets no light arguments (z up);
# the camera passes none.
TINY_LIGHT_DIR = np.array([-50.0, 30.0, 100.0]) / np.linalg.norm([-50.0, 30.0, 100.0])
TINY_AMBIENT, TINY_DIFFUSE, TINY_SPECULAR = 0.6, 0.35, 0.05
_AXIS = {"x": 0, "y": 1, "z": 2}


def tiny_shading_lut(normal: np.ndarray) -> np.ndarray:
    """Colour LUT (256,) uint8 of TinyRenderer's shading for a flat face with world normal ``normal``.

    TinyRenderer lights a fragment with ambient + diffuse + specular (exponent 2) terms that
    depend on the face normal and the light, not on the viewer, so a flat face's texels are
    all scaled by one constant, computed here in the renderer's float32 arithmetic.
    """
    n = np.asarray(normal, dtype=np.float32)
    light = TINY_LIGHT_DIR.astype(np.float32)
    nl = np.float32(n @ light)
    r = n * (2 * nl) - light
    r /= np.linalg.norm(r)
    diffuse, specular = max(np.float32(0), nl), max(np.float32(0), r[2]) ** 2
    c = np.arange(256, dtype=np.float32)
    shaded = np.float32(TINY_AMBIENT) * c + (np.float32(TINY_DIFFUSE) * diffuse
                                            + np.float32(TINY_SPECULAR) * specular) * c
    return np.minimum(shaded.astype(np.int32), 255).astype(np.uint8)


@dataclass(frozen=True, eq=False)
class RoomFace:
    """One textured inner face of the room, as TinyRenderer shows it.

    Texel coordinates (col, row) in [0, w] x [0, h] of ``texture`` map to the world point
    ``origin + col / w * du + row / h * dv`` (m). ``texture`` is already shaded. Arrays are
    read-only.
    """

    name: str
    origin: np.ndarray  # (3,) world, m
    du: np.ndarray  # (3,) world, m: along the texture's full width
    dv: np.ndarray  # (3,) world, m: along its full height
    normal: np.ndarray  # (3,) world unit normal, pointing into the room
    texture: np.ndarray  # (h, w, 3) RGB uint8

    def __post_init__(self) -> None:
        for a in (self.origin, self.du, self.dv, self.normal, self.texture):
            a.flags.writeable = False

    @property
    def corners(self) -> np.ndarray:
        """(4, 3) world corners at texel (0, 0), (w, 0), (w, h), (0, h)."""
        o, du, dv = self.origin, self.du, self.dv
        return np.stack([o, o + du, o + du + dv, o + dv])


@dataclass(frozen=True)
class RoomBox:
    """A floor or wall box: centre (world, m), half extents (m), texture and its inner face."""

    name: str
    centre: tuple[float, float, float]
    half: tuple[float, float, float]
    texture: Path
    inner: str  # the face looking into the arena, by its outward normal ("+z" = the floor's top)


def room_boxes(track: Track) -> list[RoomBox]:
    """The floor and (if the track has them) the walls, 1 m outside the arena bounds.

    The floor's top face is at the arena's floor height; the walls reach 12 m above the
    arena's ceiling.
    """
    cfg = track.spec.scenery
    ax, ay, az = track.arena.x, track.arena.y, track.arena.z
    margin, t = 1.0, 0.1  # walls 1 m outside the bounds; wall and floor half thickness, m
    fx0, fx1, fy0, fy1 = ax[0] - margin, ax[1] + margin, ay[0] - margin, ay[1] + margin
    cx, cy, hx, hy = (fx0 + fx1) / 2, (fy0 + fy1) / 2, (fx1 - fx0) / 2, (fy1 - fy0) / 2
    boxes = [RoomBox("floor", (cx, cy, az[0] - 0.01), (hx, hy, 0.01),
                     texture_file(cfg.seed, "floor", 2048, 1024, "floor"), "+z")]
    if cfg.walls:
        wall = texture_file(cfg.seed, "wall", 2048, 512, "wall")
        h = (az[1] - az[0] + 12.0) / 2
        zc = az[0] + h
        boxes += [RoomBox("wall_x0", (fx0 - t, cy, zc), (t, hy, h), wall, "+x"),
                  RoomBox("wall_x1", (fx1 + t, cy, zc), (t, hy, h), wall, "-x"),
                  RoomBox("wall_y0", (cx, fy0 - t, zc), (hx, t, h), wall, "+y"),
                  RoomBox("wall_y1", (cx, fy1 + t, zc), (hx, t, h), wall, "-y")]
    return boxes


def _signed_axis(name: str) -> tuple[int, float]:
    return _AXIS[name[1]], (1.0 if name[0] == "+" else -1.0)


def room_faces(track: Track) -> list[RoomFace]:
    """The room's inner faces with the texture block and shading TinyRenderer gives them."""
    faces, images = [], {}
    for box in room_boxes(track):
        if box.texture not in images:
            images[box.texture] = load_texture_rgb(box.texture)
        img = images[box.texture]
        (u0, v0), along = _BOX_ATLAS[box.inner]
        h, w = img.shape[:2]
        block = img[int(v0 * h):int((v0 + 0.25) * h), int(u0 * w):int((u0 + 0.25) * w)]
        centre, half = np.array(box.centre), np.array(box.half)
        k, sign = _signed_axis(box.inner)
        normal = np.zeros(3)
        normal[k] = sign
        origin = centre + normal * half
        spans = []
        for a in along:
            k, sign = _signed_axis(a)
            e = np.zeros(3)
            e[k] = 2 * half[k] * sign
            origin = origin - e / 2
            spans.append(e)
        faces.append(RoomFace(box.name, origin, spans[0], spans[1], normal,
                              cv2.LUT(block, tiny_shading_lut(normal))))
    return faces


def build_room(client: int, track: Track, visuals: bool = True) -> tuple[list[int], list[int]]:
    """Create the floor (and walls) in PyBullet client ``client``; returns (floor ids, wall ids).

    The floor collides (a plane at the arena's floor height); the walls are visual only,
    since the arena bounds are the virtual colliders. With ``visuals=False`` only the
    floor's collision is made, for a camera that paints the room (:class:`RoomPainter`).
    """
    floor, walls = [], []
    for box in room_boxes(track):
        if box.name != "floor" and not visuals:
            continue
        if visuals:
            vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=box.half, physicsClientId=client)
        else:
            # A body without a visual shape is drawn from its collision shape (a checkered plane),
            # so the floor gets a speck of a visual far beyond any camera's far plane instead.
            vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[1e-3] * 3, visualFramePosition=[0, 0, -1e4],
                                       physicsClientId=client)
        if box.name == "floor":
            col = pb.createCollisionShape(pb.GEOM_PLANE, collisionFramePosition=[0, 0, box.half[2]],
                                          physicsClientId=client)  # the visual box's top face
            b = pb.createMultiBody(0, col, vis, basePosition=list(box.centre), physicsClientId=client)
            floor.append(b)
        else:
            b = pb.createMultiBody(0, -1, vis, basePosition=list(box.centre), physicsClientId=client)
            walls.append(b)
        if visuals:
            tex = pb.loadTexture(str(box.texture), physicsClientId=client)
            pb.changeVisualShape(b, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1], physicsClientId=client)
    return floor, walls


# TinyRenderer samples its pixel (i, j) at the point (i - 0.5, j + 0.5) of the camera's K.
TINY_PIXEL_OFFSET = np.array([0.5, -0.5])


class RoomPainter:
    """Paints the room's faces into an FPV image by perspective warps, as TinyRenderer would.

    Every face is clipped to the camera's near and far planes and to the image, its
    visible polygon rasterised as a mask, and its texture warped through the plane-to-image
    homography with nearest-texel sampling. Exact while the camera is inside the room; from
    outside, faces seen from behind are left out and a warning is given once, since the
    walls' outer sides are not modelled (use ``CameraConfig(room="pybullet")`` there).
    Differences to TinyRenderer: pixels on the 1-px seams where faces meet or a face meets
    the sky, about 0.2 % of a frame.
    """

    def __init__(self, model: CameraModel, faces: Sequence[RoomFace]) -> None:
        self.model = model
        self.faces = list(faces)
        c = model.cfg
        self._mask = np.zeros((c.height, c.width), np.uint8)
        # The image's half-planes, each as (axis, sign, offset): sign * uv[axis] >= offset.
        self._image_edges = [(0, 1.0, -1.0), (0, -1.0, -float(c.width)), (1, 1.0, -1.0), (1, -1.0, -float(c.height))]
        self._top = max(float(f.corners[:, 2].max()) for f in self.faces) if self.faces else 0.0
        self._warned = False

    def contains(self, point: np.ndarray) -> bool:
        """Whether a world point (m) is inside the room (in front of every face, below the walls' top)."""
        p = np.asarray(point, dtype=float)
        return p[2] <= self._top and all((p - f.origin) @ f.normal > 0 for f in self.faces)

    @staticmethod
    def _clip(poly: list[tuple[float, ...]], axis: int, sign: float, offset: float) -> list[tuple[float, ...]]:
        """The convex polygon (a list of points) cut to its part with ``sign * x[axis] >= offset``
        (Sutherland-Hodgman). Plain floats: a face has 4-8 vertices, and numpy's per-call cost
        made this a third of the painter's time; the arithmetic is the same, value for value.
        """
        side = [sign * v[axis] - offset for v in poly]
        out = []
        n = len(poly)
        for i in range(n):
            j = (i + 1) % n
            si, sj = side[i], side[j]
            if si >= 0:
                out.append(poly[i])
            if (si >= 0) != (sj >= 0):
                t = si / (si - sj)
                out.append(tuple(a + t * (b - a) for a, b in zip(poly[i], poly[j])))
        return out

    def _visible_polygon(self, face: RoomFace, centre: np.ndarray, r_wc: np.ndarray) -> np.ndarray:
        """Pixel polygon (N, 2) of the face's visible part in TinyRenderer's pixel grid; N < 3: none."""
        c, K = self.model.cfg, self.model.K
        poly: list[tuple[float, ...]] = [tuple(v) for v in ((face.corners - centre) @ r_wc).tolist()]  # camera frame
        for sign, offset in ((1.0, c.near), (-1.0, -c.far)):
            poly = self._clip(poly, 2, sign, offset)
            if len(poly) < 3:
                return np.array(poly)
        fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
        ox, oy = float(TINY_PIXEL_OFFSET[0]), float(TINY_PIXEL_OFFSET[1])
        uv: list[tuple[float, ...]] = [(x / z * fx + cx + ox, y / z * fy + cy + oy) for x, y, z in poly]
        for axis, sign, offset in self._image_edges:  # far-off vertices would slow the rasteriser
            uv = self._clip(uv, axis, sign, offset)
            if len(uv) < 3:
                break
        return np.array(uv)

    def paint(self, image: np.ndarray, where: np.ndarray, centre: np.ndarray, r_wc: np.ndarray) -> None:
        """Paint the faces into ``image`` (H, W, 3) uint8 where ``where`` (H, W) uint8 is non-zero.

        ``centre``: camera centre (world, m); ``r_wc``: rotation OpenCV camera -> world.
        """
        if not self._warned and not self.contains(centre):
            warnings.warn(f"camera at {np.round(centre, 2).tolist()} is outside the painted room: walls seen "
                          "from outside are left out (CameraConfig(room='pybullet') draws them)",
                          RuntimeWarning, stacklevel=3)
            self._warned = True
        K, c = self.model.K, self.model.cfg
        for face in self.faces:
            if (centre - face.origin) @ face.normal <= 0:
                continue  # seen from behind
            uv = self._visible_polygon(face, centre, r_wc)
            if len(uv) < 3:
                continue
            lo = np.clip(np.floor(uv.min(0)), 0, [c.width, c.height]).astype(int)
            hi = np.clip(np.ceil(uv.max(0)) + 1, 0, [c.width, c.height]).astype(int)
            if np.any(hi <= lo):
                continue
            (x0, y0), (x1, y1) = lo, hi
            mask = self._mask[y0:y1, x0:x1]
            mask[:] = 0
            cv2.fillConvexPoly(mask, np.round((uv - lo) * 16).astype(np.int32), 255, cv2.LINE_8, shift=4)
            cv2.bitwise_and(mask, where[y0:y1, x0:x1], dst=mask)
            th, tw = face.texture.shape[:2]
            # Texel index i covers texel coordinates [i, i + 1); nearest sampling rounds, so
            # sampling at (coordinate - 0.5) gives TinyRenderer's floor(coordinate).
            origin = face.origin + 0.5 * face.du / tw + 0.5 * face.dv / th
            m = K @ np.column_stack([r_wc.T @ (face.du / tw), r_wc.T @ (face.dv / th), r_wc.T @ (origin - centre)])
            dx, dy = TINY_PIXEL_OFFSET - lo  # into TinyRenderer's pixel grid, then the ROI
            m = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]]) @ m
            warped = cv2.warpPerspective(face.texture, m, (x1 - x0, y1 - y0), flags=cv2.INTER_NEAREST,
                                         borderMode=cv2.BORDER_REPLICATE)
            cv2.copyTo(warped, mask, image[y0:y1, x0:x1])
