"""Where a rendered FPV frame's time goes (``bulletrace bench --only render``).

Two measurements, both of PyBullet's ``getCameraImage`` with TinyRenderer (one core):

- **an empty scene** at three sizes: what PyBullet spends per pixel with nothing to draw
  (clearing its buffers, copying colour and depth through its client, converting depth);
- **frames along a racing lap** at 15 Hz (``train_00``, 400×300 by default), the drone's body
  at each frame's pose as in a flight, with the scene as built and with each kind of body moved
  out of view in turn (the gates, the box props, the cylinder props, the drone, the room's
  bodies): the difference is what drawing that kind costs. The camera's whole frame
  (:meth:`bulletrace.sim.camera.Camera.render`: the raw call, the copy to numpy, the sky and the
  painted room) is timed on the same frames.

The variants alternate within each repeat, so that the host's drift falls on all alike. Each
time is the median of the repeats' means (ms a frame), with their spread (max - min); each cost
the median of the repeats' paired differences, with their lowest and highest.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import numpy as np
import pybullet as pb

from bulletrace.geometry import quat_to_pybullet
from bulletrace.sim.camera import CameraConfig
from bulletrace.sim.world import World, WorldConfig
from bulletrace.trajectory import lap_dir, load_lap

# Far below the arena's floor and out of every camera's view.
_AWAY = (0.0, 0.0, -1000.0)


@contextmanager
def moved_out_of_view(client: int, bodies: Sequence[int]) -> Iterator[None]:
    """Move ``bodies`` 1 km under the floor (out of view) for the block, then put them back: their
    positions and velocities exactly (a reset zeroes the velocity: it is set again), orientations
    within float rounding (PyBullet normalises quaternions).
    """
    home = [(*pb.getBasePositionAndOrientation(b, physicsClientId=client),
             *pb.getBaseVelocity(b, physicsClientId=client)) for b in bodies]
    try:
        for b in bodies:
            pb.resetBasePositionAndOrientation(b, _AWAY, (0.0, 0.0, 0.0, 1.0), physicsClientId=client)
        yield
    finally:
        for b, (pos, orn, lin, ang) in zip(bodies, home):
            pb.resetBasePositionAndOrientation(b, pos, orn, physicsClientId=client)
            pb.resetBaseVelocity(b, lin, ang, physicsClientId=client)


def body_groups(world: World) -> dict[str, list[int]]:
    """Every body of the world by kind: gates, box props, cylinder props, the drone and the room
    (the floor's and walls' bodies: with the painted room only the floor's collision plane).
    """
    c = world.client
    props = world.scenery["props"]
    cylinders = [b for b in props if pb.getVisualShapeData(b, physicsClientId=c)[0][2] == pb.GEOM_CYLINDER]
    return {"gates": list(world.gate_ids), "box_props": [b for b in props if b not in cylinders],
            "cylinder_props": cylinders, "drone": [world.quad],
            "room": [*world.scenery["floor"], *world.scenery["walls"]]}


def _raw(client: int, width: int, height: int, view: Sequence[float], proj: Sequence[float]) -> None:
    pb.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER,
                      flags=pb.ER_NO_SEGMENTATION_MASK, shadow=0, physicsClientId=client)


def empty_scene_ms(width: int, height: int, frames: int = 60, repeats: int = 3) -> float:
    """Median over ``repeats`` of the mean ms a frame of ``getCameraImage`` in a scene with no bodies."""
    client = pb.connect(pb.DIRECT)
    try:
        view = pb.computeViewMatrix([0, 0, 1], [1, 0, 1], [0, 0, 1], physicsClientId=client)
        proj = pb.computeProjectionMatrixFOV(60.0, width / height, 0.05, 100.0, physicsClientId=client)
        _raw(client, width, height, view, proj)
        means = []
        for _ in range(repeats):
            t = time.perf_counter()
            for _ in range(frames):
                _raw(client, width, height, view, proj)
            means.append((time.perf_counter() - t) / frames * 1e3)
        return float(np.median(means))
    finally:
        pb.disconnect(client)


def lap_views(world: World, track: str, lap: str, hz: float = 15.0
              ) -> tuple[list[list[float]], np.ndarray, np.ndarray]:
    """View matrices of the world's camera along reference ``lap`` of shipped track ``track`` every
    1/``hz`` s, with the body poses there (positions (n, 3) world m, quaternions (n, 4) wxyz).
    """
    cam = world.require_camera()
    ref = load_lap(lap_dir(track) / f"{lap}.csv", world.track)
    s = ref.sample(np.arange(ref.t0, ref.t_end, 1.0 / hz))
    views = [cam.view_matrix(s.p[k], s.q[k]) for k in range(len(s.t))]
    return views, s.p, s.q


def bench_render(track: str = "flat", lap: str = "train_00", size: tuple[int, int] = (400, 300), repeats: int = 5,
                 stride: int = 1, empty_sizes: Sequence[tuple[int, int]] = ((200, 150), (400, 300), (800, 600))
                 ) -> dict:
    """Empty-scene cost per pixel and the per-kind cost of a lap's frames (see the module's docstring).

    ``stride``: use every ``stride``-th frame of the lap (1: all of them, 15 Hz).
    """
    out: dict = {}
    for w, h in empty_sizes:
        ms = empty_scene_ms(w, h, repeats=repeats)
        out[f"empty_scene_ms_{w}x{h}"] = ms
        out[f"empty_scene_ns_per_px_{w}x{h}"] = ms * 1e6 / (w * h)
    width, height = size
    key = f"{width}x{height}"
    with World(track, WorldConfig(camera=CameraConfig(width=width, height=height))) as world:
        cam = world.require_camera()
        views, ps, qs = lap_views(world, track, lap)
        views, ps, qs = views[::stride], ps[::stride], qs[::stride]
        drone_poses = [(p.tolist(), quat_to_pybullet(q)) for p, q in zip(ps, qs)]
        proj, c = cam.projection, world.client
        groups = body_groups(world)
        variants = ["all", *(f"without_{g}" for g in groups), "nothing", "camera_render"]
        means: dict[str, list[float]] = {v: [] for v in variants}
        _raw(c, width, height, views[0], proj)
        for _ in range(repeats):
            for v in variants:
                hidden = (groups[v.removeprefix("without_")] if v.startswith("without_")
                          else [b for g in groups.values() for b in g] if v == "nothing" else [])
                follow = world.quad not in hidden  # the drone's body where the camera is, as in a flight
                with moved_out_of_view(c, hidden):
                    t = time.perf_counter()
                    for k, view in enumerate(views):
                        if follow:
                            pb.resetBasePositionAndOrientation(world.quad, *drone_poses[k], physicsClientId=c)
                        if v == "camera_render":
                            cam.render(ps[k], qs[k])
                        else:
                            _raw(c, width, height, view, proj)
                    means[v].append((time.perf_counter() - t) / len(views) * 1e3)
    out[f"lap_frames_{key}"] = len(views)
    for name, v in (("raw", "all"), ("camera_render", "camera_render"), ("raw_nothing_drawn", "nothing")):
        out[f"lap_{name}_ms_{key}"] = float(np.median(means[v]))
        out[f"lap_{name}_ms_{key}_spread"] = float(np.ptp(means[v]))
    for g in groups:
        diff = np.array(means["all"]) - np.array(means[f"without_{g}"])  # paired within each repeat
        out[f"lap_raw_ms_{key}_without_{g}"] = float(np.median(means[f"without_{g}"]))
        out[f"lap_cost_ms_{key}_{g}"] = float(np.median(diff))
        out[f"lap_cost_ms_{key}_{g}_range"] = [float(diff.min()), float(diff.max())]
        out[f"lap_bodies_{g}"] = len(groups[g])
    return out

