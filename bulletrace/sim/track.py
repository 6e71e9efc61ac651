"""Race tracks: gates, the arena and the start state, loaded from ``worlds/*.yaml``.

Track file format (all lengths in metres, world frame z up, angles in degrees)::

    name: flat                       # free text
    gates:                           # in racing order
      - position: [-1.3, 1.3, 2.1]   # centre of the opening
        yaw_deg: 135                 # direction of flight through the gate
        size: 2.5                    # optional: inner opening (square), default 2.5
    frame_width: 0.2                 # optional: width of the frame bars
    arena:                           # virtual colliders: leaving this box ends a flight
      x: [-30, 30]
      y: [-15, 15]
      z: [0, 8]
    start:                           # default reset state
      position: [4.0, -4.0, 0.5]
      yaw_deg: 135
      velocity: [0, 0, 0]            # optional
    scenery:                         # optional: what the camera sees besides the gates
      seed: 0                        # seeds the props' placement and the textures
      props: 24                      # number of boxes and pillars outside the racing line
      walls: true                    # textured walls on the arena bounds

A gate's local frame has x along the flight direction (the gate normal), y to the
left and z up; a crossing counts when the path passes the plane x = 0 in the
direction of +x with |y|, |z| inside the opening.

Besides the types, a track file must satisfy (each violation is a :class:`ConfigError`
naming the file and the field):

- angles (``yaw_deg``) within [-360, 360] degrees; arena bounds within ±10 km;
- every gate's whole frame inside the arena, and no two gates' frames overlapping: the
  frame of a gate is the box ``frame_width`` deep and ``size + 2 frame_width`` square
  around its opening (as built by :func:`bulletrace.sim.scenery.gate_urdf`), and two gates
  may not share any volume of these boxes (a gate inside another's opening included);
- the start inside the arena, at least :data:`DRONE_RADIUS` clear of every gate bar and
  :data:`DRONE_HALF_HEIGHT` above the floor (else the flight starts in a collision), with
  a speed of at most :data:`MAX_START_SPEED`;
- ``scenery.seed`` an integer in [0, 2**32), ``scenery.props`` in [0, :data:`MAX_PROPS`].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path

import numpy as np

from bulletrace.config import FLIGHT_CHECKS, ConfigError, from_mapping, load_yaml

# Tracks, URDFs and reference laps are package data (in a checkout, ./worlds links here).
WORLDS_DIR = Path(str(files("bulletrace").joinpath("worlds"))).resolve()

MAX_YAW_DEG = 360.0  # |yaw_deg| beyond one turn is taken as a mistake
MAX_EXTENT = 1e4  # m, largest |coordinate| of the arena bounds
MAX_PROPS = 1000  # scenery props (each is a PyBullet body, placed by rejection sampling)
MAX_START_SPEED = 100.0  # m/s
# The drone's collision shape (worlds/quadrotor.urdf): rotors reach 0.12 * sqrt(2) + 0.065 m
# from the centre, the body 0.03 m below it.
DRONE_RADIUS = 0.24  # m, bounding sphere
DRONE_HALF_HEIGHT = 0.03  # m
# An opening the drone's bounding sphere fits through, with a little room; and no larger than
# a gate anyone builds (a 100 m "gate" is a mistake in units).
MIN_GATE_SIZE, MAX_GATE_SIZE = 2 * DRONE_RADIUS + 0.02, 20.0  # m
MAX_GATES = 100  # each gate is a PyBullet body, a segment of the minimum-snap solve and an MPC stage


def _check_yaw(source: str, field: str, yaw_deg: float) -> None:
    if not abs(yaw_deg) <= MAX_YAW_DEG:
        raise ConfigError(source, field, f"an angle in degrees within [-{MAX_YAW_DEG:g}, {MAX_YAW_DEG:g}]", yaw_deg)


def frame_bars(size: float, bar: float) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """The four bars of a gate frame as (centre, half extents) boxes in the gate frame (m).

    The same boxes as the collision shapes of :func:`bulletrace.sim.scenery.gate_urdf`: top and
    bottom bars span the outer width, the side bars the opening's height.
    """
    h, o = size / 2 + bar / 2, size / 2 + bar
    return [((0.0, 0.0, h), (bar / 2, o, bar / 2)), ((0.0, 0.0, -h), (bar / 2, o, bar / 2)),
            ((0.0, h, 0.0), (bar / 2, bar / 2, size / 2)), ((0.0, -h, 0.0), (bar / 2, bar / 2, size / 2))]


def _gate_axes(yaw_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(normal, lateral) horizontal unit vectors (2,) of a gate with yaw ``yaw_deg``."""
    y = math.radians(yaw_deg)
    return np.array([math.cos(y), math.sin(y)]), np.array([-math.sin(y), math.cos(y)])


def frames_overlap(gate_a: GateSpec, gate_b: GateSpec, bar: float, tol: float = 1e-9) -> bool:
    """Whether the frame boxes (``bar`` deep, ``size + 2 bar`` square) of two gates share volume.

    Exact for yawed boxes: their vertical extents overlap and no separating axis exists
    among the two gates' horizontal axes (boxes that only touch do not overlap).
    """
    ha, hb = gate_a.size / 2 + bar, gate_b.size / 2 + bar
    pa, pb = np.asarray(gate_a.position, dtype=float), np.asarray(gate_b.position, dtype=float)
    if abs(pa[2] - pb[2]) >= ha + hb - tol:
        return False
    na, la = _gate_axes(gate_a.yaw_deg)
    nb, lb = _gate_axes(gate_b.yaw_deg)
    d = pb[:2] - pa[:2]
    for axis in (na, la, nb, lb):
        ra = bar / 2 * abs(na @ axis) + ha * abs(la @ axis)
        rb = bar / 2 * abs(nb @ axis) + hb * abs(lb @ axis)
        if abs(d @ axis) >= ra + rb - tol:
            return False
    return True


def distance_to_frame(gate: GateSpec, bar: float, p) -> float:
    """Distance (m) from world point ``p`` to the solid bars of ``gate``'s frame (0 inside a bar)."""
    n, lat = _gate_axes(gate.yaw_deg)
    d = np.asarray(p, dtype=float) - np.asarray(gate.position, dtype=float)
    local = np.array([d[:2] @ n, d[:2] @ lat, d[2]])
    return min(float(np.linalg.norm(np.maximum(np.abs(local - np.asarray(c)) - np.asarray(h), 0.0)))
               for c, h in frame_bars(gate.size, bar))


@dataclass
class GateSpec:
    """A square gate: centre (world m), heading yaw (degrees, the normal's direction) and opening side (m)."""

    position: tuple[float, float, float]
    yaw_deg: float
    size: float = 2.5

    def validate(self, source: str, prefix: str) -> None:
        """ConfigError naming ``source`` and the field for the first value out of range."""
        if not self.size > 0:
            raise ConfigError(source, prefix + "size", "a positive opening size in metres", self.size)
        if not MIN_GATE_SIZE <= self.size <= MAX_GATE_SIZE:
            raise ConfigError(source, prefix + "size", f"an opening in [{MIN_GATE_SIZE:g}, {MAX_GATE_SIZE:g}] m (the "
                              f"drone is {2 * DRONE_RADIUS:g} m across)", self.size)
        _check_yaw(source, prefix + "yaw_deg", self.yaw_deg)


@dataclass
class ArenaSpec:
    """The flying volume: x, y, z bounds (world m); leaving it is a collision."""

    x: tuple[float, float] = (-30.0, 30.0)
    y: tuple[float, float] = (-15.0, 15.0)
    z: tuple[float, float] = (0.0, 8.0)

    def validate(self, source: str, prefix: str) -> None:
        """ConfigError naming ``source`` and the field for bounds that are not ordered or too large."""
        for name in ("x", "y", "z"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ConfigError(source, prefix + name, "[low, high] with low < high", [lo, hi])
            if not (abs(lo) <= MAX_EXTENT and abs(hi) <= MAX_EXTENT):
                raise ConfigError(source, prefix + name, f"bounds within ±{MAX_EXTENT:g} m", [lo, hi])

    @property
    def low(self) -> np.ndarray:
        """(3,) the arena's lower corner (world m)."""
        return np.array([self.x[0], self.y[0], self.z[0]])

    @property
    def high(self) -> np.ndarray:
        """(3,) the arena's upper corner (world m)."""
        return np.array([self.x[1], self.y[1], self.z[1]])

    def contains(self, p, margin: float = 0.0) -> bool:
        """Whether point ``p`` (world m) lies inside, at least ``margin`` m from every bound."""
        return bool(np.all(np.asarray(p) >= self.low + margin) and np.all(np.asarray(p) <= self.high - margin))


@dataclass
class StartSpec:
    """Where a flight without a reference starts: position (m), yaw (degrees), velocity (m/s)."""

    position: tuple[float, float, float]
    yaw_deg: float = 0.0
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def validate(self, source: str, prefix: str) -> None:
        """ConfigError naming ``source`` and the field for the first value out of range."""
        _check_yaw(source, prefix + "yaw_deg", self.yaw_deg)
        speed = math.hypot(*self.velocity)
        if not speed <= MAX_START_SPEED:
            raise ConfigError(source, prefix + "velocity", f"a start speed of at most {MAX_START_SPEED:g} m/s",
                              list(self.velocity))


@dataclass
class SceneryConfig:
    """Background props drawn from ``seed`` (``props`` of them) and whether the arena has walls."""

    seed: int = 0
    props: int = 24
    walls: bool = True

    def validate(self, source: str, prefix: str) -> None:
        """ConfigError naming ``source`` and the field for the first value out of range."""
        # The seed feeds numpy generators (props, textures) and texture cache file names.
        def integer(v) -> bool:
            return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

        if not (integer(self.seed) and FLIGHT_CHECKS["seed"][0](self.seed)):
            raise ConfigError(source, prefix + "seed", FLIGHT_CHECKS["seed"][1], self.seed)
        if not (integer(self.props) and 0 <= self.props <= MAX_PROPS):
            raise ConfigError(source, prefix + "props", f"an integer in [0, {MAX_PROPS}]", self.props)


@dataclass
class TrackSpec:
    """A race track as written in a track file (see the module docstring)."""

    name: str
    gates: list[GateSpec]
    arena: ArenaSpec
    start: StartSpec
    frame_width: float = 0.2
    scenery: SceneryConfig = field(default_factory=SceneryConfig)

    def validate(self, source: str, prefix: str) -> None:
        """ConfigError naming ``source`` and the field: gates, arena, start and scenery, and gates inside the arena."""
        if not self.gates:
            raise ConfigError(source, prefix + "gates", "at least one gate", self.gates)
        if len(self.gates) > MAX_GATES:
            raise ConfigError(source, prefix + "gates", f"at most {MAX_GATES} gates ({len(self.gates)} given)")
        if not self.frame_width > 0:
            raise ConfigError(source, prefix + "frame_width", "a positive width in metres", self.frame_width)
        for i, g in enumerate(self.gates):
            half = g.size / 2 + self.frame_width
            yaw = math.radians(g.yaw_deg)
            lateral = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
            corners = [np.asarray(g.position) + a * half * lateral + [0, 0, b * half]
                       for a in (-1, 1) for b in (-1, 1)]
            # The whole frame must fit: a gate poking through the colliders is a track error.
            if not all(self.arena.contains(c) for c in corners):
                raise ConfigError(
                    source, f"{prefix}gates[{i}].position",
                    f"a gate whose frame (opening {g.size} m + bars) lies inside the arena "
                    f"x {list(self.arena.x)}, y {list(self.arena.y)}, z {list(self.arena.z)}",
                    list(g.position))
        self._check_overlaps(source, prefix)
        start = self.start.position
        if not self.arena.contains(start):
            raise ConfigError(source, prefix + "start.position", "a position inside the arena",
                              list(start))
        if not start[2] - self.arena.z[0] > DRONE_HALF_HEIGHT:
            raise ConfigError(source, prefix + "start.position",
                              f"a start more than {DRONE_HALF_HEIGHT} m (the drone's half height) above the "
                              f"floor at z = {self.arena.z[0]:g} m", list(start))
        for i, g in enumerate(self.gates):
            d = distance_to_frame(g, self.frame_width, start)
            if d < DRONE_RADIUS:
                raise ConfigError(
                    source, prefix + "start.position",
                    f"a start at least {DRONE_RADIUS} m (the drone's radius) clear of every gate frame, "
                    f"but it is {d:.3g} m from the frame of gates[{i}] at {list(g.position)}", list(start))

    def _check_overlaps(self, source: str, prefix: str) -> None:
        """No two gates' frame boxes share volume (see :func:`frames_overlap`)."""
        bar = self.frame_width
        pos = np.array([g.position for g in self.gates], dtype=float)
        # Quick reject by bounding spheres, then the exact box test on the remaining pairs.
        reach = np.array([math.hypot(g.size / 2 + bar, g.size / 2 + bar, bar / 2) for g in self.gates])
        for j in range(1, len(self.gates)):
            near = np.nonzero(np.linalg.norm(pos[:j] - pos[j], axis=1) < reach[:j] + reach[j])[0]
            for i in near:
                a, b = self.gates[i], self.gates[j]
                if np.allclose(pos[i], pos[j], rtol=0.0, atol=1e-6):
                    raise ConfigError(source, f"{prefix}gates[{j}].position",
                                      f"a gate at a different place from gates[{i}] (both at {list(a.position)})",
                                      list(b.position))
                if frames_overlap(a, b, bar):
                    raise ConfigError(
                        source, f"{prefix}gates[{j}].position",
                        f"a gate whose frame ({b.size + 2 * bar:g} m square, {bar:g} m deep) does not overlap "
                        f"the frame of gates[{i}] ({a.size + 2 * bar:g} m square at {list(a.position)}, yaw "
                        f"{a.yaw_deg:g} deg)", list(b.position))


class Track:
    """A loaded track with the geometry downstream code needs (arrays, gate frames)."""

    def __init__(self, spec: TrackSpec, source: str = "<track>"):
        self.spec = spec
        self.source = source
        self.name = spec.name
        self.arena = spec.arena
        self.frame_width = spec.frame_width
        self.positions = np.array([g.position for g in spec.gates], dtype=float)  # (N, 3) m
        self.yaws = np.radians([g.yaw_deg for g in spec.gates])  # (N,) rad
        self.sizes = np.array([g.size for g in spec.gates], dtype=float)  # (N,) inner opening, m
        c, s = np.cos(self.yaws), np.sin(self.yaws)
        self.normals = np.stack([c, s, np.zeros_like(c)], axis=1)  # gate x axis, world
        self.laterals = np.stack([-s, c, np.zeros_like(c)], axis=1)  # gate y axis, world

    @property
    def n_gates(self) -> int:
        """Gates in the track."""
        return len(self.positions)

    def gate_rotation(self, i: int) -> np.ndarray:
        """Rotation matrix gate frame -> world of gate ``i``."""
        return np.stack([self.normals[i], self.laterals[i], [0.0, 0.0, 1.0]], axis=1)

    def to_gate_frame(self, i: int, p_world) -> np.ndarray:
        """World point(s) (..., 3) expressed in gate ``i``'s frame."""
        d = np.asarray(p_world, dtype=float) - self.positions[i]
        return d @ self.gate_rotation(i)

    def gate_corners(self, i: int, inner: bool = True) -> np.ndarray:
        """The four corners (4, 3) of gate ``i``'s opening (or outer frame) in the world frame."""
        h = self.sizes[i] / 2 + (0.0 if inner else self.frame_width)
        local = np.array([[0, h, h], [0, -h, h], [0, -h, -h], [0, h, -h]], dtype=float)
        return self.positions[i] + local @ self.gate_rotation(i).T

    @property
    def start_position(self) -> np.ndarray:
        """(3,) the start position (world m)."""
        return np.array(self.spec.start.position, dtype=float)

    @property
    def start_yaw(self) -> float:
        """The start heading (rad, world z)."""
        return math.radians(self.spec.start.yaw_deg)

    @property
    def start_velocity(self) -> np.ndarray:
        """(3,) the start velocity (world m/s)."""
        return np.array(self.spec.start.velocity, dtype=float)

    def content_sha256(self) -> str:
        """sha256 of what reference laps depend on, as loaded: every gate's position, yaw and
        opening size, the frame width and the arena bounds (floats in canonical JSON). The
        name, start, scenery and the file's formatting and comments do not count.
        """
        import hashlib
        import json

        s = self.spec
        content = {"gates": [{"position": [float(v) for v in g.position], "yaw_deg": float(g.yaw_deg),
                              "size": float(g.size)} for g in s.gates],
                   "frame_width": float(s.frame_width),
                   "arena": {k: [float(v) for v in getattr(s.arena, k)] for k in ("x", "y", "z")}}
        return hashlib.sha256(json.dumps(content, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def resolve_track_path(name_or_path: str | Path) -> Path:
    """A path as given, or the name of a track under ``worlds/`` (``flat`` -> ``worlds/flat.yaml``)."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    return WORLDS_DIR / f"{name_or_path}.yaml"


def load_track(name_or_path: str | Path = "flat") -> Track:
    """Load and validate a track file; raises :class:`ConfigError` naming the file and field."""
    path = resolve_track_path(name_or_path)
    spec = from_mapping(TrackSpec, load_yaml(path), str(path))
    return Track(spec, str(path))
