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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bulletrace.config import ConfigError, from_mapping, load_yaml

WORLDS_DIR = Path(__file__).resolve().parent.parent / "worlds"


@dataclass
class GateSpec:
    position: tuple[float, float, float]
    yaw_deg: float
    size: float = 2.5

    def validate(self, source: str, prefix: str) -> None:
        if not self.size > 0:
            raise ConfigError(source, prefix + "size", "a positive opening size in metres", self.size)


@dataclass
class ArenaSpec:
    x: tuple[float, float] = (-30.0, 30.0)
    y: tuple[float, float] = (-15.0, 15.0)
    z: tuple[float, float] = (0.0, 8.0)

    def validate(self, source: str, prefix: str) -> None:
        for name in ("x", "y", "z"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ConfigError(source, prefix + name, "[low, high] with low < high", [lo, hi])

    @property
    def low(self) -> np.ndarray:
        return np.array([self.x[0], self.y[0], self.z[0]])

    @property
    def high(self) -> np.ndarray:
        return np.array([self.x[1], self.y[1], self.z[1]])

    def contains(self, p, margin: float = 0.0) -> bool:
        return bool(np.all(np.asarray(p) >= self.low + margin) and np.all(np.asarray(p) <= self.high - margin))


@dataclass
class StartSpec:
    position: tuple[float, float, float]
    yaw_deg: float = 0.0
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass
class SceneryConfig:
    seed: int = 0
    props: int = 24
    walls: bool = True

    def validate(self, source: str, prefix: str) -> None:
        if self.props < 0:
            raise ConfigError(source, prefix + "props", "a non-negative integer", self.props)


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
        if not self.gates:
            raise ConfigError(source, prefix + "gates", "at least one gate", self.gates)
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
        if not self.arena.contains(self.start.position):
            raise ConfigError(source, prefix + "start.position", "a position inside the arena",
                              list(self.start.position))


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
        return np.array(self.spec.start.position, dtype=float)

    @property
    def start_yaw(self) -> float:
        return math.radians(self.spec.start.yaw_deg)

    @property
    def start_velocity(self) -> np.ndarray:
        return np.array(self.spec.start.velocity, dtype=float)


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
