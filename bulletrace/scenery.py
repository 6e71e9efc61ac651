"""What the FPV camera sees besides the gates: a textured floor, walls and props.

Textures are procedural and non-repeating (multi-scale noise plus random marks, so
a corner detector finds distinct, trackable corners everywhere), drawn from a
generator seeded by the track's ``scenery.seed`` and cached as PNG files, because
PyBullet loads textures only from disk.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pybullet as pb

from bulletrace.track import Track

TEXTURE_VERSION = 3


def cache_dir() -> Path:
    """Where generated assets go: ``$BULLETRACE_CACHE`` or ``~/.cache/bulletrace``."""
    root = os.environ.get("BULLETRACE_CACHE") or Path.home() / ".cache" / "bulletrace"
    d = Path(root) / "textures"
    d.mkdir(parents=True, exist_ok=True)
    return d


def not_gate_colored(rgb: np.ndarray) -> np.ndarray:
    """Colour(s) (..., 3) in [0, 255] moved out of the gates' orange hue band, so gates stay unique."""
    rgb = np.asarray(rgb, dtype=np.uint8).reshape(-1, 1, 3)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    orange = (hsv[..., 0] <= 30) & (hsv[..., 1] >= 80)
    hsv[..., 0] = np.where(orange, (hsv[..., 0].astype(int) + 60) % 180, hsv[..., 0])
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB).reshape(-1, 3)


def make_texture(rng: np.random.Generator, width: int, height: int, palette: str = "floor") -> np.ndarray:
    """A non-repeating RGB texture (H, W, 3) uint8: smooth noise at three scales plus marks."""
    img = np.zeros((height, width), dtype=np.float32)
    for cells, amp in ((8, 0.5), (32, 0.3), (128, 0.2)):
        small = rng.random((max(2, cells * height // width), cells)).astype(np.float32)
        img += amp * cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC)
    base = {"floor": (0.35, 0.42, 0.30), "wall": (0.55, 0.55, 0.60)}[palette]
    rgb = np.stack([img * 0.6 + b for b in base], axis=-1)
    rgb = np.clip(rgb * 255, 0, 255).astype(np.uint8)
    n_marks = width * height // 1200
    for _ in range(n_marks):
        color = tuple(int(v) for v in not_gate_colored(rng.integers(0, 256, 3))[0])
        kind = rng.integers(0, 3)
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        s = int(rng.integers(4, max(5, width // 40)))
        if kind == 0:
            cv2.rectangle(rgb, (x, y), (x + s, y + int(rng.integers(4, s + 1))), color, -1)
        elif kind == 1:
            cv2.circle(rgb, (x, y), s // 2, color, -1)
        else:
            x2, y2 = x + int(rng.integers(-2 * s, 2 * s)), y + int(rng.integers(-2 * s, 2 * s))
            cv2.line(rgb, (x, y), (x2, y2), color, int(rng.integers(1, 4)))
    return rgb


def texture_file(seed: int, name: str, width: int, height: int, palette: str) -> Path:
    """Path of a cached texture, generated on first use (written atomically)."""
    path = cache_dir() / f"{name}_v{TEXTURE_VERSION}_s{seed}_{width}x{height}.png"
    if not path.exists():
        rng = np.random.default_rng([seed, sum(map(ord, name))])
        img = make_texture(rng, width, height, palette)
        tmp = path.with_suffix(f".tmp{os.getpid()}.png")
        cv2.imwrite(str(tmp), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        os.replace(tmp, path)
    return path


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-9), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))


# PyBullet maps a texture onto a GEOM_BOX as an atlas: each face shows one quarter-by-quarter
# block of the image. Per face normal: (u0, v0) of its block, and which box axis (with sign)
# runs along the block's columns (u) and rows (v). Measured from TinyRenderer's output with a
# texture that encodes its own texel coordinates (tests/test_camera.py checks it through the room).
_BOX_ATLAS = {
    "+z": ((0.75, 0.75), ("+x", "+y")),
    "+x": ((0.00, 0.50), ("-z", "+y")),
    "-x": ((0.50, 0.75), ("+y", "-z")),
    "+y": ((0.00, 0.75), ("+x", "-z")),
    "-y": ((0.25, 0.50), ("+x", "+z")),
}
# TinyRenderer's lighting in PyBullet when getCameraImage gets no light arguments (z up).
TINY_LIGHT_DIR = np.array([-50.0, 30.0, 100.0]) / np.linalg.norm([-50.0, 30.0, 100.0])
TINY_AMBIENT, TINY_DIFFUSE, TINY_SPECULAR = 0.6, 0.35, 0.05


def tiny_shading_lut(normal: np.ndarray) -> np.ndarray:
    """Colour LUT (256,) uint8 of TinyRenderer's shading for a flat face with world normal ``normal``.

    TinyRenderer lights every fragment with ambient + diffuse + specular (exponent 2) terms
    that depend only on the face normal and the light, not the viewer, so a flat face's
    texels are scaled by one constant, computed here in the renderer's float32 arithmetic.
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


@dataclass(frozen=True)
class RoomFace:
    """One textured inner face of the room (floor or a wall), as TinyRenderer shows it.

    Texel coordinates (col, row) in [0, w] x [0, h] of ``texture`` map to the world point
    ``origin + col / w * du + row / h * dv`` (m); ``texture`` is already shaded.
    """

    name: str
    origin: np.ndarray  # (3,) world, m
    du: np.ndarray  # (3,) world, m: along the texture's full width
    dv: np.ndarray  # (3,) world, m: along its full height
    normal: np.ndarray  # (3,) world unit normal, pointing into the room
    texture: np.ndarray  # (h, w, 3) RGB uint8

    @property
    def corners(self) -> np.ndarray:
        """(4, 3) world corners at texel (0, 0), (w, 0), (w, h), (0, h)."""
        o, du, dv = self.origin, self.du, self.dv
        return np.stack([o, o + du, o + du + dv, o + dv])


@dataclass(frozen=True)
class _RoomBox:
    name: str
    centre: tuple[float, float, float]
    half: tuple[float, float, float]
    texture: Path
    inner: str  # the face that looks into the arena


def _room_boxes(track: Track) -> list[_RoomBox]:
    """Floor and walls as PyBullet boxes: a convex room around the arena, open at the top."""
    cfg = track.spec.scenery
    ax, ay, az = track.arena.x, track.arena.y, track.arena.z
    margin, t = 1.0, 0.1  # walls 1 m outside the bounds; wall half thickness, m
    fx0, fx1, fy0, fy1 = ax[0] - margin, ax[1] + margin, ay[0] - margin, ay[1] + margin
    cx, cy, hx, hy = (fx0 + fx1) / 2, (fy0 + fy1) / 2, (fx1 - fx0) / 2, (fy1 - fy0) / 2
    boxes = [_RoomBox("floor", (cx, cy, az[0] - 0.01), (hx, hy, 0.01),
                      texture_file(cfg.seed, "floor", 2048, 1024, "floor"), "+z")]
    if cfg.walls:
        wall = texture_file(cfg.seed, "wall", 2048, 512, "wall")
        h = (az[1] - az[0] + 12.0) / 2
        zc = az[0] + h
        boxes += [_RoomBox("wall_x0", (fx0 - t, cy, zc), (t, hy, h), wall, "+x"),
                  _RoomBox("wall_x1", (fx1 + t, cy, zc), (t, hy, h), wall, "-x"),
                  _RoomBox("wall_y0", (cx, fy0 - t, zc), (hx, t, h), wall, "+y"),
                  _RoomBox("wall_y1", (cx, fy1 + t, zc), (hx, t, h), wall, "-y")]
    return boxes


def room_faces(track: Track) -> list[RoomFace]:
    """The room's inner faces with the texture block and shading TinyRenderer gives them.

    Drawing these with a perspective warp reproduces TinyRenderer's image of the floor and
    walls (see :class:`bulletrace.camera.Camera`), at a small fraction of its cost.
    """
    faces = []
    axis = {"x": 0, "y": 1, "z": 2}
    for box in _room_boxes(track):
        (u0, v0), (along_u, along_v) = _BOX_ATLAS[box.inner]
        img = cv2.cvtColor(cv2.imread(str(box.texture), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        h, w = img.shape[:2]
        block = img[int(v0 * h):int((v0 + 0.25) * h), int(u0 * w):int((u0 + 0.25) * w)]
        centre, half = np.array(box.centre), np.array(box.half)
        normal = np.zeros(3)
        normal[axis[box.inner[1]]] = 1.0 if box.inner[0] == "+" else -1.0
        origin = centre + normal * half
        span = []
        for a in (along_u, along_v):
            k, sign = axis[a[1]], (1.0 if a[0] == "+" else -1.0)
            e = np.zeros(3)
            e[k] = 2 * half[k] * sign
            origin = origin - e / 2
            span.append(e)
        faces.append(RoomFace(box.name, origin, span[0], span[1], normal, cv2.LUT(block, tiny_shading_lut(normal))))
    return faces


def build_scenery(client: int, track: Track, room_visuals: bool = True) -> dict[str, list[int]]:
    """Create floor, walls and props in PyBullet client ``client``; returns body ids by kind.

    The floor is a collision plane at z = 0 under a thin textured box. Walls stand 1 m
    outside the arena bounds and are visual only (the bounds themselves are the virtual
    colliders). With ``room_visuals=False`` the floor keeps only its collision and no walls
    are made: the camera then paints the room itself (:func:`room_faces`). Props (boxes,
    pillars) keep at least 4 m from every gate and from the straight lines between
    consecutive gates.
    """
    cfg = track.spec.scenery
    ax, ay, az = track.arena.x, track.arena.y, track.arena.z
    bodies: dict[str, list[int]] = {"floor": [], "walls": [], "props": []}
    for box in _room_boxes(track):
        if box.name != "floor" and not room_visuals:
            continue
        if room_visuals:
            vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=box.half, physicsClientId=client)
        else:
            # A body without a visual shape is drawn from its collision shape (a checkered plane),
            # so the floor gets a speck of a visual far beyond any camera's far plane instead.
            vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[1e-3] * 3, visualFramePosition=[0, 0, -1e4],
                                       physicsClientId=client)
        if box.name == "floor":
            # The collision plane at the arena floor is the top face of the visual box.
            col = pb.createCollisionShape(pb.GEOM_PLANE, collisionFramePosition=[0, 0, box.half[2]],
                                          physicsClientId=client)
            b = pb.createMultiBody(0, col, vis, basePosition=list(box.centre), physicsClientId=client)
        else:
            b = pb.createMultiBody(0, -1, vis, basePosition=list(box.centre), physicsClientId=client)
        if room_visuals:
            tex = pb.loadTexture(str(box.texture), physicsClientId=client)
            pb.changeVisualShape(b, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1], physicsClientId=client)
        bodies["floor" if box.name == "floor" else "walls"].append(b)

    rng = np.random.default_rng([cfg.seed, 7])
    gates = track.positions
    segs = [(gates[i, :2], gates[(i + 1) % len(gates), :2]) for i in range(len(gates))]
    placed, tries = 0, 0
    while placed < cfg.props and tries < 200 * max(cfg.props, 1):
        tries += 1
        xy = np.array([rng.uniform(ax[0] + 1, ax[1] - 1), rng.uniform(ay[0] + 1, ay[1] - 1)])
        if min(np.linalg.norm(gates[:, :2] - xy, axis=1)) < 4.0:
            continue
        if min(_segment_distance(xy, a, b) for a, b in segs) < 4.0:
            continue
        color = [*(not_gate_colored(rng.uniform(25, 240, 3))[0] / 255.0).tolist(), 1.0]
        if rng.random() < 0.5:
            half = rng.uniform([0.3, 0.3, 0.3], [1.2, 1.2, 1.5])
            v = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half.tolist(), rgbaColor=color, physicsClientId=client)
            c = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half.tolist(), physicsClientId=client)
            z = half[2]
        else:
            r, hh = rng.uniform(0.2, 0.6), rng.uniform(1.5, 4.0)
            v = pb.createVisualShape(pb.GEOM_CYLINDER, radius=r, length=2 * hh, rgbaColor=color,
                                     physicsClientId=client)
            c = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=r, height=2 * hh, physicsClientId=client)
            z = hh
        yaw = rng.uniform(-np.pi, np.pi)
        orn = pb.getQuaternionFromEuler([0, 0, yaw])
        b = pb.createMultiBody(0, c, v, basePosition=[xy[0], xy[1], az[0] + z], baseOrientation=orn,
                               physicsClientId=client)
        bodies["props"].append(b)
        placed += 1
    return bodies


GATE_COLOR = (1.0, 0.42, 0.05, 1.0)


def gate_urdf(size: float = 2.5, bar: float = 0.2) -> str:
    """URDF text of a square gate with inner opening ``size`` and frame bars ``bar`` (m).

    Link frame: x = direction of flight through the gate, y left, z up, origin at the
    centre of the opening. ``worlds/gate.urdf`` is this function's output for the defaults.
    """
    h = size / 2 + bar / 2
    outer = size + 2 * bar
    boxes = [((0, 0, h), (bar, outer, bar)), ((0, 0, -h), (bar, outer, bar)),
             ((0, h, 0), (bar, bar, size)), ((0, -h, 0), (bar, bar, size))]

    def fmt(v) -> str:
        return " ".join(f"{x:.6g}" for x in v)

    vis = "".join(f'    <visual><origin xyz="{fmt(o)}"/><geometry><box size="{fmt(s)}"/></geometry>'
                  f'<material name="gate_orange"/></visual>\n' for o, s in boxes)
    col = "".join(f'    <collision><origin xyz="{fmt(o)}"/><geometry><box size="{fmt(s)}"/></geometry>'
                  f'</collision>\n' for o, s in boxes)
    return (
        '<?xml version="1.0"?>\n'
        f'<!-- Square racing gate: {size:g} m inner opening, {bar:g} m frame bars, static.\n'
        '     Link frame: x = direction of flight through the gate, y left, z up, origin at the\n'
        '     centre of the opening. Generated by bulletrace.scenery.gate_urdf. -->\n'
        '<robot name="gate">\n'
        f'  <material name="gate_orange"><color rgba="{fmt(GATE_COLOR)}"/></material>\n'
        '  <link name="frame">\n'
        '    <inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>\n'
        f'{vis}{col}'
        '  </link>\n'
        '</robot>\n'
    )


def gate_urdf_file(size: float, bar: float) -> Path:
    """The shipped ``worlds/gate.urdf`` for the default gate, else a generated, cached one."""
    from bulletrace.track import WORLDS_DIR

    text = gate_urdf(size, bar)
    shipped = WORLDS_DIR / "gate.urdf"
    if shipped.exists() and shipped.read_text() == text:
        return shipped
    path = cache_dir().parent / "urdf" / f"gate_{size:.4g}_{bar:.4g}.urdf"
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text() != text:
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(text)
        os.replace(tmp, path)
    return path


def build_gates(client: int, track: Track) -> list[int]:
    """Load one static gate body per track gate; returns their body ids in racing order."""
    ids = []
    for i in range(track.n_gates):
        path = gate_urdf_file(float(track.sizes[i]), track.frame_width)
        orn = pb.getQuaternionFromEuler([0.0, 0.0, float(track.yaws[i])])
        ids.append(pb.loadURDF(str(path), track.positions[i].tolist(), orn, useFixedBase=True,
                               physicsClientId=client))
    return ids
