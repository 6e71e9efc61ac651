"""The FPV camera: intrinsics agree with the rendered image, the image rolls with the body."""

import math

import cv2
import numpy as np
import pybullet as pb
import pytest

from bulletrace.geometry import quat_from_axis_angle, quat_from_yaw, quat_mul, rot_to_quat
from bulletrace.sim.camera import CameraConfig, intrinsics
from bulletrace.sim.track import load_track
from bulletrace.sim.world import QuadState, World, WorldConfig


@pytest.fixture(scope="module")
def world():
    track = load_track("flat")
    track.spec.scenery.props = 0
    w = World(track, WorldConfig(camera=CameraConfig(width=400, height=300)))
    yield w
    w.close()


def camera_pose_facing_gate(track, i: int, dist: float, roll: float, offset=(0.0, 0.0)):
    """Body pose whose camera looks level at gate i from ``dist`` m before it, rolled by ``roll``."""
    g, n, lat = track.positions[i], track.normals[i], track.laterals[i]
    q = quat_from_yaw(float(track.yaws[i]))
    q = quat_mul(q, quat_from_axis_angle([0, 1, 0], math.radians(25.0)))  # pitch down: optical axis level
    q = quat_mul(q, quat_from_axis_angle([math.cos(math.radians(25)), 0, math.sin(math.radians(25))], roll))
    return g - dist * n + offset[0] * lat + [0, 0, offset[1]], q


def orange_corners(img: np.ndarray, near: np.ndarray) -> np.ndarray:
    """The 4 outer corners of the largest orange (gate-coloured) region within 4 px of ``near``."""
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)
    mask = cv2.inRange(hsv, (5, 150, 60), (22, 255, 255))
    # Only look around the predicted quadrilateral, so gates further away cannot merge with it.
    roi = np.zeros_like(mask)
    cv2.fillConvexPoly(roi, np.round(near).astype(np.int32), 255)
    roi = cv2.dilate(roi, np.ones((9, 9), np.uint8))
    mask &= roi
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    c = max(contours, key=cv2.contourArea)
    poly = cv2.approxPolyDP(c, 3.0, True).reshape(-1, 2).astype(float)
    assert len(poly) == 4, poly
    return poly


@pytest.mark.parametrize("roll_deg,offset",
                         [(0.0, (0.0, 0.0)), (20.0, (0.3, -0.2)), (-35.0, (0.5, -0.3)), (10.0, (0.0, 0.5))])
def test_gate_corner_projects_onto_rendered_corner(world, roll_deg, offset):
    track = world.track
    p, q = camera_pose_facing_gate(track, 2, 6.0, math.radians(roll_deg), offset)
    mount = world.camera.mount
    # Place the body so that the camera itself sits at the chosen point.
    from bulletrace.geometry import quat_to_rot
    p = p - quat_to_rot(q) @ mount
    img = world.camera.render(p, q)
    corners = track.gate_corners(2, inner=False) - 0.1 * track.normals[2]  # the front face of the frame
    uv, front = world.camera.project(corners, p, q)
    assert front.all() and world.camera.in_image(uv).all()
    found = orange_corners(img, uv)
    d = np.linalg.norm(found[None, :, :] - uv[:, None, :], axis=2).min(axis=1)
    assert d.max() <= 2.0, (d, uv, found)


def _gate_top_edge(img: np.ndarray, near: np.ndarray) -> tuple[float, np.ndarray]:
    """Angle (deg) of the rendered gate's top edge, atan2(dv, du) from its left to its right
    end in pixel coordinates (u right, v down), and the centre (u, v) of its four corners."""
    c = orange_corners(img, near)
    top = c[np.argsort(c[:, 1])[:2]]
    left, right = top[np.argsort(top[:, 0])]
    return math.degrees(math.atan2(right[1] - left[1], right[0] - left[0])), c.mean(axis=0)


# Sign of the roll, from the conventions: body x forward, y left, z up; a positive roll θ about
# body x (right-handed) turns body y towards +z and body z towards -y: the left side rises, the
# drone banks right. The camera rolls with it, clockwise as seen from behind, so the scene turns
# counter-clockwise on the screen. In pixel coordinates (OpenCV: u right, v down) that is
# atan2(v - cy, u - cx) of every point decreasing by θ, and a level edge rising to the right:
# its angle atan2(dv, du) from left to right end becomes -θ.


@pytest.mark.parametrize("roll_deg", [30.0, -30.0])
def test_image_rolls_with_the_drone(world, roll_deg):
    """Rolled about the (level) optical axis through the camera centre, the image turns rigidly
    by -roll about the principal point."""
    from bulletrace.geometry import quat_to_rot

    track = world.track
    (p0, q0), (p1, q1) = (camera_pose_facing_gate(track, 2, 6.0, math.radians(r)) for r in (0.0, roll_deg))
    # Keep the camera centre (not the body origin) in place, so the roll is a pure rotation.
    p0, p1 = p0 - quat_to_rot(q0) @ world.camera.mount, p1 - quat_to_rot(q1) @ world.camera.mount
    top = np.array([track.positions[2] + [0, 0, 1.45]])
    uv0, _ = world.camera.project(top, p0, q0)
    uv1, _ = world.camera.project(top, p1, q1)
    c = world.camera.K[:2, 2]
    a0 = math.atan2(*(uv0[0] - c)[::-1])
    a1 = math.atan2(*(uv1[0] - c)[::-1])
    turn = math.degrees(math.remainder(a1 - a0, 2 * math.pi))
    assert turn == pytest.approx(-roll_deg, abs=1e-6)
    # The rendered image agrees: the gate's top edge, level without roll, is at -roll.
    corners = track.gate_corners(2, inner=False) - 0.1 * track.normals[2]
    angles = []
    for p, q in ((p0, q0), (p1, q1)):
        uv, _ = world.camera.project(corners, p, q)
        angles.append(_gate_top_edge(world.camera.render(p, q), uv)[0])
    assert angles[0] == pytest.approx(0.0, abs=0.5)
    assert angles[1] == pytest.approx(-roll_deg, abs=1.0)  # measured: within 0.3°


def test_positive_body_x_roll_banks_the_image(world):
    """A roll of +20° about body x itself (25° below the optical axis): the scene turns
    counter-clockwise on the screen (the top edge rises to the right) and, because body x points
    below the optical axis, the camera also swings right, so the gate moves left in the image.
    Measured: edge at -16°, gate centre 38 px left of its unrolled position."""
    track = world.track
    corners = track.gate_corners(2, inner=False) - 0.1 * track.normals[2]
    p, q0 = camera_pose_facing_gate(track, 2, 6.0, 0.0)
    out = {}
    for roll in (0.0, 20.0, -20.0):
        q = quat_mul(q0, quat_from_axis_angle([1.0, 0.0, 0.0], math.radians(roll)))
        uv, _ = world.camera.project(corners, p, q)
        out[roll] = _gate_top_edge(world.camera.render(p, q), uv)
    (a0, c0), (a_pos, c_pos), (a_neg, c_neg) = out[0.0], out[20.0], out[-20.0]
    assert abs(a0) < 0.5
    assert -20.0 < a_pos < -10.0 and 10.0 < a_neg < 20.0
    assert c_pos[0] < c0[0] - 20.0 and c_neg[0] > c0[0] + 20.0


def test_intrinsics_match_fov_and_resolution():
    for w, h in [(400, 300), (800, 600)]:
        k = intrinsics(w, h, 80.0)
        assert k[0, 0] == pytest.approx((w / 2) / math.tan(math.radians(40)))
        assert k[0, 0] == k[1, 1]
        assert (k[0, 2], k[1, 2]) == (w / 2 - 0.5, h / 2 - 0.5)
    cfg = CameraConfig(width=800, height=600)
    assert cfg.vfov_deg == pytest.approx(math.degrees(2 * math.atan(math.tan(math.radians(40)) * 0.75)))


def test_view_matrix_matches_pybullet_lookat(world):
    cam = world.camera
    p = np.array([1.0, 2.0, 3.0])
    q = rot_to_quat(np.eye(3))
    centre, r_wc = cam.pose(p, q)
    up = -r_wc[:, 1]
    expected = pb.computeViewMatrix(centre.tolist(), (centre + r_wc[:, 2]).tolist(), up.tolist())
    np.testing.assert_allclose(cam.view_matrix(p, q), expected, atol=1e-5)


def test_render_shape_and_content(world):
    img = world.render(QuadState.hover([4.0, -4.0, 2.1], yaw=math.radians(135)))
    assert img.shape == (300, 400, 3) and img.dtype == np.uint8
    assert img.std() > 10  # not a blank frame
    gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    corners = cv2.goodFeaturesToTrack(gray, 200, 0.01, 8)
    assert corners is not None and len(corners) >= 40  # the scene gives a tracker something


def _gate_view(w: World):
    """Body pose 6 m before gate 2, level optical axis, the camera itself at the chosen point;
    and the projected outer corners of the gate's front face there."""
    from bulletrace.geometry import quat_to_rot

    track = w.track
    p, q = camera_pose_facing_gate(track, 2, 6.0, 0.0)
    p = p - quat_to_rot(q) @ w.camera.mount
    uv, _ = w.camera.project(track.gate_corners(2, inner=False) - 0.1 * track.normals[2], p, q)
    return p, q, uv


def _gate_mask(img: np.ndarray, near: np.ndarray) -> np.ndarray:
    """Gate-coloured pixels within 4 px of the projected quadrilateral ``near``."""
    mask = cv2.inRange(cv2.cvtColor(img, cv2.COLOR_RGB2HSV), (5, 150, 60), (22, 255, 255))
    roi = cv2.dilate(cv2.fillConvexPoly(np.zeros_like(mask), np.round(near).astype(np.int32), 255),
                     np.ones((9, 9), np.uint8))
    return (mask & roi) > 0


def test_opengl_without_egl_falls_back_to_tinyrenderer(monkeypatch):
    """Where the EGL plugin cannot be loaded, renderer="opengl" warns and renders exactly what
    renderer="tiny" renders (the same renderer in the same process, painted room included)."""
    import bulletrace.sim.world as world_mod

    track = load_track("flat")
    track.spec.scenery.props = 0
    with World(track, WorldConfig(camera=CameraConfig())) as w:
        p, q, uv = _gate_view(w)
        tiny = w.camera.render(p, q)
    monkeypatch.setattr(world_mod, "load_egl", lambda client: False)
    with pytest.warns(RuntimeWarning, match="hardware renderer not available"):
        w = World(track, WorldConfig(camera=CameraConfig(renderer="opengl")))
    with w:
        assert w.camera.renderer_used == "tiny" and w.camera.room_used == "warp"
        img = w.camera.render(p, q)
    np.testing.assert_array_equal(img, tiny)
    found = orange_corners(img, uv)
    assert np.linalg.norm(found[None] - uv[:, None], axis=2).min(axis=1).max() <= 2.0


def test_hardware_renderer_draws_the_same_geometry():
    """With EGL (a GPU's or Mesa's software GL), renderer="opengl" draws the scene in hardware,
    with the floor and walls as PyBullet bodies, and the gate lands where TinyRenderer and the
    camera model put it. Only the geometry is compared: the two renderers shade and texture
    differently (measured here, Mesa llvmpipe: the walls and floor show different textures, mean
    pixel difference 74 levels), but the gate mask agrees (IoU 0.91) and its corners lie within
    0.11 px of the projection (TinyRenderer: 1.5 px, its half-pixel offset)."""
    import warnings

    track = load_track("flat")
    track.spec.scenery.props = 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        w = World(track, WorldConfig(camera=CameraConfig(renderer="opengl")))
    with w:
        if w.camera.renderer_used != "opengl":
            assert any("hardware renderer not available" in str(c.message) for c in caught)
            pytest.skip("PyBullet's EGL plugin cannot be loaded here (no libEGL); the fallback is tested above")
        assert w.camera.room_used == "pybullet"
        p, q, uv = _gate_view(w)
        hw = w.camera.render(p, q)
    with World(track, WorldConfig(camera=CameraConfig(room="pybullet"))) as w:
        tiny = w.camera.render(p, q)
    assert hw.shape == tiny.shape == (300, 400, 3) and hw.std() > 10
    found = orange_corners(hw, uv)
    assert np.linalg.norm(found[None] - uv[:, None], axis=2).min(axis=1).max() <= 2.0
    a, b = _gate_mask(hw, uv), _gate_mask(tiny, uv)
    assert a.sum() > 0.02 * a.size
    assert (a & b).sum() / (a | b).sum() >= 0.8


@pytest.mark.parametrize("cfg", [CameraConfig(), CameraConfig(width=200, height=150, far=20.0)],
                         ids=["default", "far_20m"])
def test_painted_room_matches_tinyrenderer(cfg):
    """The warped floor and walls equal TinyRenderer's own drawing of them, up to seam pixels."""
    from dataclasses import replace

    from bulletrace.trajectory import lap_dir, load_lap

    track = load_track("flat")
    ref = load_lap(lap_dir("flat") / "train_03.csv", track)
    s = ref.sample(np.linspace(ref.t0, ref.t_end, 10))
    frames = {}
    for room in ("pybullet", "warp"):
        with World(track, WorldConfig(camera=replace(cfg, room=room))) as w:
            assert w.camera.room_used == room and (len(w.scenery["walls"]) > 0) == (room == "pybullet")
            frames[room] = np.array([w.camera.render(s.p[k], s.q[k]) for k in range(len(s.p))], dtype=int)
    diff = np.abs(frames["warp"] - frames["pybullet"]).max(axis=-1)
    # Measured: mean 0.11 levels; 0.2 % of pixels (the 1-px seams where two faces meet) differ.
    assert diff.mean() < 0.6
    assert (diff > 20).mean(axis=(1, 2)).max() < 0.01


def test_painted_room_warns_when_the_camera_leaves_it():
    import warnings

    track = load_track("flat")
    track.spec.scenery.props = 0
    with World(track, WorldConfig(camera=CameraConfig(width=64, height=48))) as w:
        painter = w.camera.painter
        assert painter.contains([0.0, 0.0, 2.0]) and painter.contains([30.9, 15.9, 19.9])
        assert not painter.contains([31.1, 0.0, 2.0]) and not painter.contains([0.0, 0.0, -0.1])
        assert not painter.contains([0.0, 0.0, 20.1])  # the walls reach 12 m above the 8 m ceiling
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            w.render(QuadState.hover([0.0, 0.0, 2.0]))
        with pytest.warns(RuntimeWarning, match="outside the painted room"):
            w.render(QuadState.hover([35.0, 0.0, 2.0], yaw=math.pi))


def test_room_setting_is_validated():
    from bulletrace.config import ConfigError

    with pytest.raises(ConfigError, match="room"):
        WorldConfig(camera=CameraConfig(room="painted")).validate("<test>", "")


def _clip_reference(poly: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Sutherland-Hodgman on a half-plane x @ normal >= offset, in numpy (the painter's before it was vectorised)."""
    side = poly @ normal - offset
    out = []
    for i in range(len(poly)):
        j = (i + 1) % len(poly)
        if side[i] >= 0:
            out.append(poly[i])
        if (side[i] >= 0) != (side[j] >= 0):
            out.append(poly[i] + side[i] / (side[i] - side[j]) * (poly[j] - poly[i]))
    return np.array(out).reshape(-1, poly.shape[1])


def test_room_polygon_clipping_matches_sutherland_hodgman():
    """The painter's plain-float clip gives the numpy form's vertices (within 1e-12 m) on random
    convex polygons against axis half-planes through, beside and beyond them."""
    from bulletrace.sim.room import RoomPainter

    rng = np.random.default_rng(3)
    cases = 0
    for _ in range(300):
        d = int(rng.integers(2, 4))
        angles = np.sort(rng.uniform(0, 2 * np.pi, int(rng.integers(3, 9))))
        poly = np.zeros((len(angles), d))
        poly[:, 0], poly[:, 1] = np.cos(angles), np.sin(angles)
        if d == 3:  # a planar polygon, tilted: every axis, z (the near and far planes) included, cuts it
            q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
            poly = poly @ q
        poly = poly * rng.uniform(0.1, 50) + rng.uniform(-20, 20, d)
        axis, sign = int(rng.integers(d)), float(rng.choice([-1.0, 1.0]))
        offset = float(sign * poly[:, axis].mean() + rng.uniform(-30, 30))
        normal = np.zeros(d)
        normal[axis] = sign
        got = np.array(RoomPainter._clip([tuple(v) for v in poly.tolist()], axis, sign, offset)).reshape(-1, d)
        want = _clip_reference(poly, normal, offset)
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        cases += bool(0 < len(want) and not np.array_equal(want, poly))  # cut through (not all kept or all dropped)
    assert cases > 50


def _visible_polygon_reference(painter, face, centre, r_wc):
    """RoomPainter._visible_polygon as it was in numpy (before it was vectorised), for the comparison below."""
    from bulletrace.sim.room import TINY_PIXEL_OFFSET

    c, K = painter.model.cfg, painter.model.K
    poly = (face.corners - centre) @ r_wc
    for normal, offset in ((np.array([0.0, 0.0, 1.0]), c.near), (np.array([0.0, 0.0, -1.0]), -c.far)):
        poly = _clip_reference(poly, normal, offset)
        if len(poly) < 3:
            return poly
    uv = poly[:, :2] / poly[:, 2:] * [K[0, 0], K[1, 1]] + K[:2, 2] + TINY_PIXEL_OFFSET
    edges = [(np.array([1.0, 0.0]), -1.0), (np.array([-1.0, 0.0]), -c.width),
             (np.array([0.0, 1.0]), -1.0), (np.array([0.0, -1.0]), -c.height)]
    for normal, offset in edges:
        uv = _clip_reference(uv, normal, offset)
        if len(uv) < 3:
            break
    return uv


def test_room_visible_polygons_are_the_numpy_forms_exactly():
    """Every face's visible pixel polygon from 200 random camera poses in the flat room equals the
    numpy form's bit for bit (the painted images therefore too)."""
    from bulletrace.geometry import quat_to_rot

    rng = np.random.default_rng(5)
    with World("flat", WorldConfig(camera=CameraConfig(width=200, height=150))) as w:
        cam = w.require_camera()
        painter = cam.painter
        assert painter is not None
        a = w.track.arena
        clipped = 0
        for _ in range(200):
            centre = rng.uniform(np.asarray(a.low) + 0.3, np.asarray(a.high) - 0.3)
            q = rng.standard_normal(4)
            r_wc = quat_to_rot(q / np.linalg.norm(q)) @ cam.R_body_cam
            for face in painter.faces:
                got = painter._visible_polygon(face, centre, r_wc)
                want = _visible_polygon_reference(painter, face, centre, r_wc)
                assert np.array_equal(got.reshape(-1, want.shape[1] if want.ndim == 2 else 2),
                                      want.reshape(-1, want.shape[1] if want.ndim == 2 else 2))
                clipped += len(want) >= 3
        assert clipped > 200  # faces in view, not only empty polygons
