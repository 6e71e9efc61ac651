"""The quadrotor in the PyBullet world: hover, free fall, rate response, model agreement, events."""

import math

import numpy as np
import pytest

from bulletrace.bench.mpc import simulate_model
from bulletrace.geometry import GRAVITY, quat_from_yaw, quat_integrate, quat_to_rot, rot_to_quat
from bulletrace.sim.camera import CameraConfig
from bulletrace.sim.quadrotor import QuadrotorConfig
from bulletrace.sim.track import load_track
from bulletrace.sim.world import QuadState, World, WorldConfig


def make_world(camera: CameraConfig | None = None, **quad) -> World:
    track = load_track("flat")
    track.spec.scenery.props = 0  # nothing to bump into but the gates
    return World(track, WorldConfig(quadrotor=QuadrotorConfig(**quad), camera=camera))


def test_hover_holds_altitude_for_5s():
    with make_world() as w:
        w.reset(QuadState.hover([10.0, 0.0, 2.0]))
        zs = []
        for _ in range(50):
            info = w.step([GRAVITY, 0, 0, 0], n_steps=50)  # 0.1 s each
            zs.append(w.state().p[2])
        assert info.collision is None
        assert abs(w.t - 5.0) < 1e-9
        assert max(abs(z - 2.0) for z in zs) < 0.02


def test_free_fall_matches_gravity():
    with make_world(motor_tau=0.0) as w:
        w.reset(QuadState.hover([10.0, 0.0, 7.0]))
        w.step([0.0, 0, 0, 0], n_steps=500)  # 1 s
        s = w.state()
        assert s.p[2] == pytest.approx(7.0 - 0.5 * GRAVITY * 1.0, abs=0.01)
        assert s.v[2] == pytest.approx(-GRAVITY, abs=0.01)


def rate_step_t90(tau: float, gain: float, target: float = 3.0) -> tuple[float, float]:
    """Time to 90 % of a roll-rate step in PyBullet, and the linear loop's prediction."""
    with make_world(motor_tau=tau, rate_gain=(gain, gain, 12.0)) as w:
        w.reset(QuadState.hover([10.0, 0.0, 4.0]))
        t90 = None
        for k in range(1, 200):
            w.step([GRAVITY, target, 0, 0])
            if w.state().omega[0] >= 0.9 * target:
                t90 = k * w.dt
                break
    # Independent prediction: J ω̇ = τ_act, τ_act lags τ_cmd = J K (ω_d − ω) with time constant tau.
    dt, om, a, t = 1e-5, 0.0, 0.0, 0.0  # a = actual angular acceleration command (lagged)
    while om < 0.9 * target:
        a_cmd = gain * (target - om)
        a += (a_cmd - a) * (dt / tau if tau > 0 else 1.0)
        om += a * dt
        t += dt
    return t90, t


@pytest.mark.parametrize("tau", [0.03, 0.06])
def test_body_rate_step_follows_motor_lag(tau):
    t90, predicted = rate_step_t90(tau, 25.0)
    assert t90 is not None
    assert t90 == pytest.approx(predicted, rel=0.15, abs=0.006)


def test_slower_motors_give_slower_rate_response():
    fast, _ = rate_step_t90(0.01, 25.0)
    slow, _ = rate_step_t90(0.06, 25.0)
    assert slow > fast


def test_pybullet_flight_agrees_with_simplified_model():
    # Near-zero motor lag and a stiff rate loop: the body rates follow the command almost
    # at once, which is what the simplified model (ω = command) assumes.
    with make_world(motor_tau=1e-4, rate_gain=(300.0, 300.0, 120.0)) as w:
        x0 = QuadState.hover([0.0, 0.0, 5.0], yaw=0.3, v=(2.0, 0.0, 0.0))
        w.reset(x0)
        x = x0.as_array()
        dt = w.dt
        for k in range(1000):  # 2 s, command changes smoothly
            t = k * dt
            u = np.array([GRAVITY + 2.0 * math.sin(2.0 * t), 0.8 * math.sin(3.0 * t),
                          0.6 * math.cos(2.5 * t) - 0.6, 0.3 * math.sin(1.5 * t)])
            w.step(u)
            x = simulate_model(x, u, dt, dt, rate_tau=0.0)
        err = np.linalg.norm(w.state().p - x[:3])
        assert w.collision is None
        assert err < 0.05, err


def test_rates_are_clipped_to_max_rate():
    with make_world(motor_tau=0.0) as w:
        w.reset(QuadState.hover([10.0, 0.0, 4.0]))
        w.step([GRAVITY, 0, 0, 20.0], n_steps=250)
        assert abs(w.state().omega[2]) <= 6.0 + 0.05


def fly_straight(w: World, p0, direction_yaw: float, speed: float, seconds: float):
    """Start at p0 moving along yaw at ``speed`` with thrust cancelling gravity (ballistic-free line)."""
    v = speed * np.array([math.cos(direction_yaw), math.sin(direction_yaw), 0.0])
    w.reset(QuadState.hover(p0, yaw=direction_yaw, v=v))
    return w.step([GRAVITY, 0, 0, 0], n_steps=int(seconds / w.dt))


def test_flying_through_gate_opening_counts_it():
    with make_world(motor_tau=0.0) as w:
        g = w.track.positions[0]
        yaw = w.track.yaws[0]
        n = w.track.normals[0]
        info = fly_straight(w, g - 3.0 * n + [0, 0, 0.6], yaw, 5.0, 1.0)
        assert info.collision is None
        assert info.new_gates == [0]
        assert info.next_gate == 1
        assert info.gate_times[0] == pytest.approx(0.6, abs=0.01)


def test_clipping_gate_frame_is_a_collision():
    with make_world(motor_tau=0.0) as w:
        g = w.track.positions[0]
        n, lat = w.track.normals[0], w.track.laterals[0]
        # Aim at the side bar: 1.35 m off-centre along the gate's lateral axis.
        info = fly_straight(w, g - 3.0 * n + 1.35 * lat, w.track.yaws[0], 5.0, 1.5)
        assert info.collision == "gate"
        assert info.new_gates == []
        assert info.done
        t = w.t
        again = w.step([GRAVITY, 0, 0, 0], 10)
        assert again.collision == "gate" and w.t == t


def test_passing_gate_out_of_order_does_not_count():
    with make_world(motor_tau=0.0) as w:
        g, n = w.track.positions[2], w.track.normals[2]
        info = fly_straight(w, g - 3.0 * n, w.track.yaws[2], 5.0, 1.0)
        assert info.collision is None and info.new_gates == [] and info.next_gate == 0


def test_leaving_the_arena_ends_the_episode():
    with make_world(motor_tau=0.0) as w:
        info = fly_straight(w, [27.0, 0.0, 4.0], 0.0, 10.0, 1.0)
        assert info.collision == "arena"
        assert 29.9 < w.state().p[0] < 30.1
        w.reset(QuadState.hover([0.0, 12.0, 7.5], v=(0.0, 0.0, 3.0)))
        assert w.step([GRAVITY, 0, 0, 0], 500).collision == "arena"


@pytest.mark.parametrize("room", ["pybullet", "warp"])
def test_touching_the_floor_ends_the_episode(room):
    # Whether PyBullet or the camera draws the floor, it collides at z = 0.
    with make_world(camera=CameraConfig(width=64, height=48, room=room), motor_tau=0.0) as w:
        w.reset(QuadState.hover([10.0, 3.0, 1.0]))
        info = w.step([0.0, 0, 0, 0], n_steps=1000)
        assert info.collision == "floor"
        assert w.t == pytest.approx(math.sqrt(2 * (1.0 - 0.03) / GRAVITY), abs=0.01)  # until the hull's bottom touches


def test_lap_completes_after_last_gate():
    # Teleport through each gate in order: the monitor counts them and reports the lap time.
    with make_world(motor_tau=0.0) as w:
        times: list[float] = []
        for i in range(w.track.n_gates):
            g, n = w.track.positions[i], w.track.normals[i]
            w.reset(QuadState.hover(g - 0.5 * n, yaw=w.track.yaws[i], v=5.0 * n), t=float(i))
            if i:
                w.race.gate_times, w.race.next_gate = times, i
            info = w.step([GRAVITY, 0, 0, 0], n_steps=100)
            times = list(w.race.gate_times)
        assert info.lap_complete and info.done
        assert info.lap_time == pytest.approx(9.0, abs=0.01)


def test_reset_restores_state_exactly():
    with make_world() as w:
        s0 = QuadState.hover([1.0, 2.0, 3.0], yaw=0.5, v=(1.0, 0.0, 0.0))
        s0.omega = np.array([0.1, -0.2, 0.3])
        s = w.reset(s0)
        np.testing.assert_allclose(s.as_array(), s0.as_array(), atol=1e-9)


def test_quat_integrate_matches_axis_angle():
    q = quat_integrate(quat_from_yaw(0.0), np.array([0.0, 0.0, 1.0]), 0.5)
    np.testing.assert_allclose(q, quat_from_yaw(0.5), atol=1e-12)


def test_rot_to_quat_inverts_quat_to_rot_near_every_branch():
    """Random attitudes and half-turns about x, y, z (where w ~ 0 and another component is largest)."""
    rng = np.random.default_rng(3)
    q = rng.normal(size=(2000, 4))
    q[:3] = [[1e-9, 1.0, 0.0, 0.0], [1e-9, 0.0, 1.0, 0.0], [1e-9, 0.0, 0.0, 1.0]]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.where(q[:, :1] >= 0, 1.0, -1.0)
    back = rot_to_quat(quat_to_rot(q))
    assert (back[:, 0] >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(back, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(back, q, atol=1e-9)
    np.testing.assert_allclose(rot_to_quat(np.eye(3)), [1.0, 0.0, 0.0, 0.0], atol=1e-15)


@pytest.mark.parametrize("quad,message", [({"motor_tau": float("nan")}, "motor_tau"),
                                          ({"max_thrust": 5.0}, "max_thrust"),
                                          ({"rate_gain": (25.0, -1.0, 12.0)}, "rate_gain")])
def test_bad_world_config_is_refused(quad, message):
    from bulletrace.config import ConfigError

    with pytest.raises(ConfigError, match=message):
        World("flat", WorldConfig(quadrotor=QuadrotorConfig(**quad), camera=None))


def test_world_refuses_a_client_in_use():

    with make_world() as w:
        with pytest.raises(ValueError, match="already has bodies"):
            World("flat", WorldConfig(camera=None), client=w.client)


def test_a_pose_is_rendered_with_the_drones_body_there_not_at_its_start():
    """Near the lap's end the camera looks back at the start, near which the body is: drawn there,
    the drone would be a phantom no flight sees. render_pose (and render(state)) draw the frame as
    a flight has it, the body behind its camera, and put the body back (pose and velocity within
    1e-12: the velocity is ~0.1 m/s and rad/s, so a lost one fails)."""
    import pybullet as pb

    from bulletrace.bench.render import lap_views, moved_out_of_view

    with World("flat", WorldConfig(camera=CameraConfig(width=200, height=150))) as w:
        _, ps, qs = lap_views(w, "flat", "train_00")
        w.step([GRAVITY + 2.0, 0.5, -0.3, 0.2], 50)  # moving, so that a lost velocity would show
        velocity = pb.getBaseVelocity(w.quad, physicsClientId=w.client)
        assert np.linalg.norm(velocity[0]) > 0.1 and np.linalg.norm(velocity[1]) > 0.1
        cam, home = w.require_camera(), pb.getBasePositionAndOrientation(w.quad, physicsClientId=w.client)
        phantom = []
        for k in range(len(ps) - 30, len(ps), 3):  # the lap's last two seconds
            with moved_out_of_view(w.client, [w.quad]):
                unseen = cam.render(ps[k], qs[k])
            phantom.append(int(np.any(cam.render(ps[k], qs[k]) != unseen, axis=2).sum()))
            np.testing.assert_array_equal(w.render_pose(ps[k], qs[k]), unseen)
            state = QuadState(ps[k], qs[k], np.zeros(3), np.zeros(3))
            np.testing.assert_array_equal(w.render(state), unseen)
            pos, orn = pb.getBasePositionAndOrientation(w.quad, physicsClientId=w.client)
            assert np.allclose(pos, home[0], rtol=0, atol=1e-12) and np.allclose(orn, home[1], rtol=0, atol=1e-12)
            assert np.allclose(pb.getBaseVelocity(w.quad, physicsClientId=w.client), velocity, rtol=0, atol=1e-12)
        s, now = w.state(), pb.getBasePositionAndOrientation(w.quad, physicsClientId=w.client)
        np.testing.assert_array_equal(w.render_pose(s.p, s.q), w.render())  # at its own pose: nothing moves
        assert pb.getBasePositionAndOrientation(w.quad, physicsClientId=w.client) == now
    assert sum(n > 10 for n in phantom) >= 2  # the phantom is there for a camera that does not move the body
