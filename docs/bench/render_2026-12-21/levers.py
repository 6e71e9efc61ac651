"""Two rendering levers measured and not taken (ad hoc, 2026-12-21; docs/bench.md, "Where a lap's
400×300 frame goes, and two more levers").

1. Tiles: render only the screen rectangles that can hold geometry (each visual shape's box,
   clipped at the near plane and projected; overlapping rectangles merged while that saves a call),
   each through an off-centre projection of the same camera, and paste them into an empty frame.
   Timed with the rectangles computed in the loop (in Python), and rendering precomputed ones only.
2. Sliced cylinders: the 13 cylinder props as explicit 32-sided meshes cut into slices along their
   height (4, and 1 for comparison), in place of PyBullet's cylinders (TinyRenderer builds those
   from a convex hull whose long sliver triangles it rasterises by bounding box). This changes
   the images.

The drone's body is put at each frame's pose, as in a flight. The variants alternate within each
of 3 repeats. Run from a checkout, one core, nothing else running:
    OMP_NUM_THREADS=1 taskset -c 1 python docs/bench/render_2026-12-21/levers.py > levers.json
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence

import numpy as np
import pybullet as pb

from bulletrace.bench.render import body_groups, lap_views, moved_out_of_view
from bulletrace.geometry import quat_to_pybullet
from bulletrace.sim.camera import CameraConfig
from bulletrace.sim.world import World, WorldConfig

W, H = 400, 300
EDGES = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
Rect = tuple[int, int, int, int]  # x0, y0, w, h (px)


def raw(client: int, w: int, h: int, view: Sequence[float], proj: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """TinyRenderer's RGBA (h, w, 4) uint8 and depth (h, w) float32."""
    _, _, rgba, depth, _ = pb.getCameraImage(w, h, view, proj, renderer=pb.ER_TINY_RENDERER,
                                             flags=pb.ER_NO_SEGMENTATION_MASK, shadow=0, physicsClientId=client)
    return np.asarray(rgba, np.uint8).reshape(h, w, 4), np.asarray(depth, np.float32).reshape(h, w)


def window_projection(proj: Sequence[float], x0: int, y0: int, w: int, h: int) -> list[float]:
    """The projection that draws pixels [x0, x0+w) x [y0, y0+h) of the W x H frame into a w x h image."""
    p = np.array(proj, float).reshape(4, 4).T
    m = np.eye(4)
    m[0, 0], m[0, 3] = W / w, W / w - 2 * x0 / w - 1
    m[1, 1], m[1, 3] = H / h, 1 - H / h + 2 * y0 / h
    return (m @ p).T.ravel().tolist()


def shape_boxes(client: int, skip: int) -> np.ndarray:
    """World corners (n, 8, 3) of every box, cylinder and sphere visual's bounding box, body ``skip``
    (the drone, which moves) left out.
    """
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    out = []
    for n in range(pb.getNumBodies(physicsClientId=client)):
        body = pb.getBodyUniqueId(n, physicsClientId=client)
        if body == skip:
            continue
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=client)
        r = np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
        for v in pb.getVisualShapeData(body, physicsClientId=client):
            kind, dims = v[2], np.array(v[3])
            half = {pb.GEOM_BOX: dims / 2, pb.GEOM_CYLINDER: np.array([dims[1], dims[1], dims[0] / 2]),
                    pb.GEOM_SPHERE: np.full(3, dims[0])}[kind]
            rl = np.array(pb.getMatrixFromQuaternion(v[6])).reshape(3, 3)
            out.append((r @ (rl @ (signs * half).T + np.array(v[5])[:, None])).T + np.array(pos))
    return np.array(out)


def rectangles(boxes: np.ndarray, eye: np.ndarray, r_wc: np.ndarray, K: np.ndarray, near: float,
               call_px: float) -> list[Rect]:
    """Screen rectangles holding each box's part in front of the near plane (+2 px), merged."""
    rects = []
    for box in (boxes - eye) @ r_wc:
        z = box[:, 2]
        if (z < near).all():
            continue
        pts = [box[z >= near]]
        for a, b in EDGES:
            if (z[a] >= near) != (z[b] >= near):
                t = (near - z[a]) / (z[b] - z[a])
                pts.append((box[a] + t * (box[b] - box[a]))[None])
        p = np.concatenate(pts)
        u, v = K[0, 0] * p[:, 0] / p[:, 2] + K[0, 2], K[1, 1] * p[:, 1] / p[:, 2] + K[1, 2]
        x0, y0 = max(int(np.floor(u.min())) - 2, 0), max(int(np.floor(v.min())) - 2, 0)
        x1, y1 = min(int(np.ceil(u.max())) + 3, W), min(int(np.ceil(v.max())) + 3, H)
        if x1 > x0 and y1 > y0:
            rects.append((x0, y0, x1 - x0, y1 - y0))
    return merge(rects, call_px)


def merge(rects: list[Rect], call_px: float) -> list[Rect]:
    """Merge the pair whose union adds the fewest pixels, while that is fewer than a call's cost."""
    while len(rects) > 1:
        best = None
        for i in range(len(rects)):
            for j in range(i + 1, len(rects)):
                (ax, ay, aw, ah), (bx, by, bw, bh) = rects[i], rects[j]
                x0, y0, x1, y1 = min(ax, bx), min(ay, by), max(ax + aw, bx + bw), max(ay + ah, by + bh)
                ox = max(0, min(ax + aw, bx + bw) - max(ax, bx))
                oy = max(0, min(ay + ah, by + bh) - max(ay, by))
                extra = (x1 - x0) * (y1 - y0) - (aw * ah + bw * bh - ox * oy)
                if extra < call_px and (best is None or extra < best[0]):
                    best = (extra, i, j, (x0, y0, x1 - x0, y1 - y0))
        if best is None:
            break
        _, i, j, r = best
        rects = [x for k, x in enumerate(rects) if k not in (i, j)] + [r]
    return rects


def tiled(client: int, view: Sequence[float], proj: Sequence[float], rects: list[Rect]
          ) -> tuple[np.ndarray, np.ndarray]:
    """The W x H frame from its ``rects`` rendered alone, the rest empty (white, depth at the far plane)."""
    rgba, depth = np.full((H, W, 4), 255, np.uint8), np.ones((H, W), np.float32)
    for x0, y0, w, h in rects:
        c, d = raw(client, w, h, view, window_projection(proj, x0, y0, w, h))
        rgba[y0:y0 + h, x0:x0 + w], depth[y0:y0 + h, x0:x0 + w] = c, d
    return rgba, depth


def cylinder_mesh(radius: float, length: float, sides: int = 32, slices: int = 4
                  ) -> tuple[list[list[float]], list[list[float]], list[int]]:
    """Vertices, radial normals and triangle indices of a closed cylinder along z (m)."""
    verts, normals, idx = [], [], []
    for z in np.linspace(-length / 2, length / 2, slices + 1):
        for i in range(sides):
            a = 2 * np.pi * i / sides
            verts.append([radius * np.cos(a), radius * np.sin(a), z])
            normals.append([np.cos(a), np.sin(a), 0.0])
    for k in range(slices):
        for i in range(sides):
            a, b = k * sides + i, k * sides + (i + 1) % sides
            idx += [a, b, b + sides, a, b + sides, a + sides]
    for z, sign in ((length / 2, 1.0), (-length / 2, -1.0)):
        centre = len(verts)
        verts.append([0.0, 0.0, z])
        normals.append([0.0, 0.0, sign])
        for i in range(sides):
            a = 2 * np.pi * i / sides
            verts.append([radius * np.cos(a), radius * np.sin(a), z])
            normals.append([0.0, 0.0, sign])
        for i in range(sides):
            j = (i + 1) % sides
            idx += [centre, centre + 1 + i, centre + 1 + j] if sign > 0 else [centre, centre + 1 + j, centre + 1 + i]
    return verts, normals, idx


def main() -> None:
    """Both levers on the lap's frames; the JSON to stdout."""
    out: dict = {}
    with World("flat", WorldConfig(camera=CameraConfig(width=W, height=H))) as world:
        cam, c, quad = world.require_camera(), world.client, world.quad
        views, ps, qs = lap_views(world, "flat", "train_00")
        drone = [(p.tolist(), quat_to_pybullet(q)) for p, q in zip(ps, qs)]
        poses = [(views[k], *cam.pose(ps[k], qs[k])) for k in range(len(views))]
        boxes = shape_boxes(c, quad)
        proj = cam.projection

        def timed(frame: Callable[[int], object]) -> tuple[float, list]:
            t, results = time.perf_counter(), []
            for k in range(len(views)):
                pb.resetBasePositionAndOrientation(quad, *drone[k], physicsClientId=c)
                results.append(frame(k))
            return (time.perf_counter() - t) / len(views) * 1e3, results

        # A call's cost in pixels: a 1x1 window's time over a full frame's mean time per pixel.
        one_px_ms, _ = timed(lambda k: raw(c, 1, 1, views[k], window_projection(proj, W // 2, H // 2, 1, 1)))
        full_ms0, _ = timed(lambda k: raw(c, W, H, views[k], proj))
        call_px = one_px_ms / (full_ms0 / (W * H))
        full_ms, tile_ms, render_only_ms, calls, area = [], [], [], [], []
        for _ in range(3):  # alternating, so that drift falls on both
            ms, fulls = timed(lambda k: raw(c, W, H, views[k], proj))
            full_ms.append(ms)
            ready = [rectangles(boxes, eye, r_wc, cam.K, cam.cfg.near, call_px) for _, eye, r_wc in poses]
            ms, _ = timed(lambda k: tiled(c, views[k], proj, ready[k]))  # noqa: B023 (called at once)
            render_only_ms.append(ms)

            def tile(k: int) -> tuple[np.ndarray, np.ndarray]:
                rects = rectangles(boxes, poses[k][1], poses[k][2], cam.K, cam.cfg.near, call_px)
                calls.append(len(rects))
                area.append(sum(w * h for _, _, w, h in rects) / (W * H))
                return tiled(c, views[k], proj, rects)

            ms, tiles = timed(tile)
            tile_ms.append(ms)
        differing = [int(np.any(f[0] != t[0], axis=2).sum()) for f, t in zip(fulls, tiles)]
        bg_differing = [int(((f[1] >= 1) != (t[1] >= 1)).sum()) for f, t in zip(fulls, tiles)]
        out["tiles"] = {
            "frames": len(views), "one_pixel_window_ms": one_px_ms, "call_cost_px": call_px,
            "full_frame_ms": full_ms, "tiled_ms": tile_ms, "tiled_render_only_ms": render_only_ms,
            "calls_per_frame_mean": float(np.mean(calls)),
            "tiled_area_fraction_mean": float(np.mean(area)),
            "pixels_differing_max": max(differing), "pixels_differing_total": sum(differing),
            "frames_with_a_differing_pixel": sum(d > 0 for d in differing),
            "background_mask_differing_max": max(bg_differing)}

        cylinders = body_groups(world)["cylinder_props"]
        _, built = timed(lambda k: raw(c, W, H, views[k], proj)[0])
        meshes: dict[int, list[int]] = {}
        for slices in (4, 1):
            meshes[slices] = []
            for body in cylinders:
                v = pb.getVisualShapeData(body, physicsClientId=c)[0]
                pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=c)
                verts, normals, idx = cylinder_mesh(v[3][1], v[3][0], slices=slices)
                shape = pb.createVisualShape(pb.GEOM_MESH, vertices=verts, indices=idx, normals=normals,
                                             rgbaColor=v[7], physicsClientId=c)
                meshes[slices].append(pb.createMultiBody(0, -1, shape, basePosition=pos, baseOrientation=orn,
                                                         physicsClientId=c))
        variants = {"as_built": meshes[4] + meshes[1], "sliced_4": cylinders + meshes[1],
                    "sliced_1": cylinders + meshes[4]}
        ms_of: dict[str, list[float]] = {name: [] for name in variants}
        images: dict[str, list] = {}
        for _ in range(3):
            for name, hidden in variants.items():
                with moved_out_of_view(c, hidden):
                    ms, images[name] = timed(lambda k: raw(c, W, H, views[k], proj)[0])
                ms_of[name].append(ms)
        out["sliced_cylinders"] = {
            "cylinders": len(cylinders), **{f"{name}_ms": m for name, m in ms_of.items()},
            "as_built_pixels_differing_from_the_scene_before": sum(
                int(np.any(a != b, axis=2).sum()) for a, b in zip(built, images["as_built"])),
            "pixels_changed_fraction_mean_sliced_4": float(np.mean(
                [np.any(a != b, axis=2).mean() for a, b in zip(built, images["sliced_4"])]))}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
