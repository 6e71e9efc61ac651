"""Two rendering levers measured and not taken (ad hoc, 2026-12-21; docs/bench.md, "Rendering").

1. Tiles: render only the screen rectangles that can hold geometry (each visual shape's box,
   clipped at the near plane and projected; overlapping rectangles merged while that saves a call),
   each through an off-centre projection of the same camera, and paste them into an empty frame.
2. Sliced cylinders: the 13 cylinder props as explicit 32-sided meshes cut into 4 slices along their
   height, in place of PyBullet's cylinders (TinyRenderer builds those from a convex hull whose long
   sliver triangles it rasterises by bounding box). This changes the images.

Run from a checkout, one core, nothing else running:
    OMP_NUM_THREADS=1 taskset -c 1 python docs/bench/render_2026-12-21/levers.py > levers.json
"""

from __future__ import annotations

import json
import time

import numpy as np
import pybullet as pb

from bulletrace.apps.bench_render import body_groups, lap_views, moved_out_of_view
from bulletrace.sim.camera import CameraConfig
from bulletrace.sim.world import World, WorldConfig

W, H, CALL_PX = 400, 300, 3900  # one call costs about as much as 3900 empty pixels (measured)
EDGES = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]


def raw(client, w, h, view, proj):
    _, _, rgba, depth, _ = pb.getCameraImage(w, h, view, proj, renderer=pb.ER_TINY_RENDERER,
                                             flags=pb.ER_NO_SEGMENTATION_MASK, shadow=0, physicsClientId=client)
    return np.asarray(rgba, np.uint8).reshape(h, w, 4), np.asarray(depth, np.float32).reshape(h, w)


def window_projection(proj, x0, y0, w, h):
    """The projection that draws pixels [x0, x0+w) x [y0, y0+h) of the W x H frame into a w x h image."""
    p = np.array(proj, float).reshape(4, 4).T
    m = np.eye(4)
    m[0, 0], m[0, 3] = W / w, W / w - 2 * x0 / w - 1
    m[1, 1], m[1, 3] = H / h, 1 - H / h + 2 * y0 / h
    return (m @ p).T.ravel().tolist()


def shape_boxes(client):
    """World corners (n, 8, 3) of every box, cylinder and sphere visual's bounding box."""
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    out = []
    for n in range(pb.getNumBodies(physicsClientId=client)):
        body = pb.getBodyUniqueId(n, physicsClientId=client)
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=client)
        r = np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
        for v in pb.getVisualShapeData(body, physicsClientId=client):
            kind, dims = v[2], np.array(v[3])
            half = {pb.GEOM_BOX: dims / 2, pb.GEOM_CYLINDER: np.array([dims[1], dims[1], dims[0] / 2]),
                    pb.GEOM_SPHERE: np.full(3, dims[0])}[kind]
            rl = np.array(pb.getMatrixFromQuaternion(v[6])).reshape(3, 3)
            out.append((r @ (rl @ (signs * half).T + np.array(v[5])[:, None])).T + np.array(pos))
    return np.array(out)


def rectangles(boxes, eye, r_wc, K, near):
    """Screen rectangles (x0, y0, w, h) holding each box's part in front of the near plane (+2 px)."""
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
    return merge(rects)


def merge(rects):
    """Merge the pair whose union adds the fewest pixels, while that is fewer than a call's cost."""
    rects = [tuple(r) for r in rects]
    while len(rects) > 1:
        best = None
        for i in range(len(rects)):
            for j in range(i + 1, len(rects)):
                (ax, ay, aw, ah), (bx, by, bw, bh) = rects[i], rects[j]
                x0, y0, x1, y1 = min(ax, bx), min(ay, by), max(ax + aw, bx + bw), max(ay + ah, by + bh)
                ox = max(0, min(ax + aw, bx + bw) - max(ax, bx))
                oy = max(0, min(ay + ah, by + bh) - max(ay, by))
                extra = (x1 - x0) * (y1 - y0) - (aw * ah + bw * bh - ox * oy)
                if extra < CALL_PX and (best is None or extra < best[0]):
                    best = (extra, i, j, (x0, y0, x1 - x0, y1 - y0))
        if best is None:
            break
        _, i, j, r = best
        rects = [x for k, x in enumerate(rects) if k not in (i, j)] + [r]
    return rects


def tiled(client, view, proj, rects):
    rgba, depth = np.full((H, W, 4), 255, np.uint8), np.ones((H, W), np.float32)
    for x0, y0, w, h in rects:
        c, d = raw(client, w, h, view, window_projection(proj, x0, y0, w, h))
        rgba[y0:y0 + h, x0:x0 + w], depth[y0:y0 + h, x0:x0 + w] = c, d
    return rgba, depth


def cylinder_mesh(radius, length, sides=32, slices=4):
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


def main():
    out = {}
    with World("flat", WorldConfig(camera=CameraConfig(width=W, height=H))) as world:
        cam, c = world.require_camera(), world.client
        views, ps, qs = lap_views(world, "flat", "train_00")
        boxes = shape_boxes(c)
        poses = []
        for p, q in zip(ps, qs):
            eye, r_wc = cam.pose(p, q)
            poses.append((cam.view_matrix(p, q), rectangles(boxes, eye, r_wc, cam.K, cam.cfg.near)))
        full_ms, tile_ms, differing, bg_differing = [], [], [], []
        for _ in range(3):  # alternating, so that drift falls on both
            t = time.perf_counter()
            fulls = [raw(c, W, H, v, cam._proj) for v, _ in poses]
            full_ms.append((time.perf_counter() - t) / len(poses) * 1e3)
            t = time.perf_counter()
            tiles = [tiled(c, v, cam._proj, r) for v, r in poses]
            tile_ms.append((time.perf_counter() - t) / len(poses) * 1e3)
        for (fc, fd), (tc, td) in zip(fulls, tiles):
            differing.append(int(np.any(fc != tc, axis=2).sum()))
            bg_differing.append(int(((fd >= 1) != (td >= 1)).sum()))
        out["tiles"] = {
            "frames": len(poses), "full_frame_ms": full_ms, "tiled_ms": tile_ms,
            "calls_per_frame_mean": float(np.mean([len(r) for _, r in poses])),
            "tiled_area_fraction_mean": float(np.mean([sum(w * h for _, _, w, h in r) / (W * H) for _, r in poses])),
            "pixels_differing_max": max(differing), "pixels_differing_total": sum(differing),
            "frames_with_a_differing_pixel": sum(d > 0 for d in differing), "background_mask_differing_max": max(bg_differing)}

        cylinders = body_groups(world)["cylinder_props"]
        built = [raw(c, W, H, v, cam._proj)[0] for v, _ in poses]
        meshes = []
        for body in cylinders:
            v = pb.getVisualShapeData(body, physicsClientId=c)[0]
            pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=c)
            verts, normals, idx = cylinder_mesh(v[3][1], v[3][0])
            shape = pb.createVisualShape(pb.GEOM_MESH, vertices=verts, indices=idx, normals=normals,
                                         rgbaColor=v[7], physicsClientId=c)
            meshes.append(pb.createMultiBody(0, -1, shape, basePosition=pos, baseOrientation=orn, physicsClientId=c))
        as_built_ms, sliced_ms = [], []
        for _ in range(3):
            with moved_out_of_view(c, meshes):
                t = time.perf_counter()
                for v, _ in poses:
                    raw(c, W, H, v, cam._proj)
                as_built_ms.append((time.perf_counter() - t) / len(poses) * 1e3)
            with moved_out_of_view(c, cylinders):
                t = time.perf_counter()
                sliced = [raw(c, W, H, v, cam._proj)[0] for v, _ in poses]
                sliced_ms.append((time.perf_counter() - t) / len(poses) * 1e3)
        out["sliced_cylinders"] = {
            "cylinders": len(cylinders), "as_built_ms": as_built_ms, "sliced_ms": sliced_ms,
            "pixels_changed_fraction_mean": float(np.mean([np.any(a != b, axis=2).mean() for a, b in zip(built, sliced)]))}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
