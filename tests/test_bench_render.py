"""The render benchmark's plumbing (bulletrace bench --only render): hiding bodies hides them and puts
them back (within 1e-12: PyBullet normalises quaternions), the groups hold every body, and the
figures come out (their values are measurements, not asserted)."""

import numpy as np
import pybullet as pb
import pytest

from bulletrace.bench.render import bench_render, body_groups, lap_views, moved_out_of_view
from bulletrace.sim.camera import CameraConfig
from bulletrace.sim.world import World, WorldConfig


def test_hidden_gates_vanish_from_the_frame_and_come_back_exactly():
    with World("flat", WorldConfig(camera=CameraConfig(width=80, height=60))) as w:
        views, ps, qs = lap_views(w, "flat", "train_00")
        p, q = ps[0], qs[0]
        poses = [pb.getBasePositionAndOrientation(b, physicsClientId=w.client) for b in w.gate_ids]
        before = w.require_camera().render(p, q)
        with moved_out_of_view(w.client, w.gate_ids):
            hidden = w.require_camera().render(p, q)
        after = w.require_camera().render(p, q)
        back = [pb.getBasePositionAndOrientation(b, physicsClientId=w.client) for b in w.gate_ids]
        assert np.allclose(np.array([(*a, *b) for a, b in back]), np.array([(*a, *b) for a, b in poses]),
                           rtol=0, atol=1e-12)
    gate_px = np.any(before != hidden, axis=2).mean()
    assert gate_px > 0.02  # the first gate fills part of the view from the lap's start
    np.testing.assert_array_equal(after, before)  # same process, same scene: the same pixels


@pytest.mark.parametrize("room", ["warp", "pybullet"])
def test_the_groups_are_every_body_once(room):
    """Every body of the client is in one group, so 'nothing drawn' hides everything: with the room
    painted (its floor a collision plane) and with the room's faces as PyBullet bodies."""
    with World("flat", WorldConfig(camera=CameraConfig(width=80, height=60, room=room))) as w:
        groups = body_groups(w)
        ids = [b for g in groups.values() for b in g]
        c = w.client
        every = [pb.getBodyUniqueId(i, physicsClientId=c) for i in range(pb.getNumBodies(physicsClientId=c))]
        assert len(ids) == len(set(ids)) and sorted(ids) == sorted(every)
        assert len(groups["gates"]) == w.track.n_gates and groups["drone"] == [w.quad]
        def kinds(bodies):
            return {pb.getVisualShapeData(b, physicsClientId=c)[0][2] for b in bodies}

        assert kinds(groups["cylinder_props"]) == {pb.GEOM_CYLINDER} and kinds(groups["box_props"]) == {pb.GEOM_BOX}
        if room == "pybullet":
            assert len(groups["room"]) > 1  # the floor and its walls


def test_the_figures_come_out_for_every_group():
    out = bench_render(size=(80, 60), repeats=2, stride=20, empty_sizes=((40, 30),))
    assert out["lap_frames_80x60"] >= 5
    for g in ("gates", "box_props", "cylinder_props", "drone", "room"):
        lo, hi = out[f"lap_cost_ms_80x60_{g}_range"]
        assert lo <= out[f"lap_cost_ms_80x60_{g}"] <= hi and out[f"lap_raw_ms_80x60_without_{g}"] > 0
    assert out["lap_bodies_gates"] == 10 and out["lap_bodies_drone"] == 1
    assert out["empty_scene_ns_per_px_40x30"] > 0 and out["lap_camera_render_ms_80x60"] > 0
    assert out["lap_raw_ms_80x60_spread"] >= 0
