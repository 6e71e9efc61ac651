"""Speed benchmarks behind ``tools/bench.py``; every figure is measured, none asserted.

Each benchmark returns a flat dict of numbers. Run on one core (the tool pins the
process) so figures compare with the targets in the issues.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pybullet as pb

from bulletrace.camera import CameraConfig
from bulletrace.geometry import GRAVITY, rot_to_quat
from bulletrace.rollout import Observation, RolloutConfig, rollout
from bulletrace.track import load_track
from bulletrace.world import QuadState, World, WorldConfig

if TYPE_CHECKING:
    from bulletrace.control.mpc import MPCConfig


class _HoverPolicy:
    """Constant hover command (a :class:`bulletrace.rollout.Policy`)."""

    def __init__(self, rate_hz: float = 100.0):
        self.rate_hz = rate_hz

    def reset(self) -> None:
        pass

    def act(self, obs: Observation) -> np.ndarray:
        return np.array([GRAVITY, 0.0, 0.0, 0.0])


def _poses(track) -> list[QuadState]:
    """Camera poses around the track, facing each gate from 5 m before it."""
    return [QuadState.hover(track.positions[i] - 5.0 * track.normals[i], float(track.yaws[i]))
            for i in range(track.n_gates)]


def bench_physics(seconds: float = 20.0) -> dict:
    """Physics + rate-control steps per second (hover, camera off)."""
    with World("flat", WorldConfig(camera=None)) as w:
        w.reset(QuadState.hover([10.0, 0.0, 2.0]))
        n = int(seconds * w.cfg.physics_hz)
        t = time.perf_counter()
        for _ in range(n // 50):
            w.step([GRAVITY, 0.0, 0.0, 0.0], 50)
        el = time.perf_counter() - t
    return {"physics_steps_per_s": n / el, "physics_hz": w.cfg.physics_hz}


def bench_camera(sizes=((400, 300), (800, 600)), frames: int = 30) -> dict:
    """FPV frames/s beside a raw getCameraImage of the same PyBullet scene, matrices, size and flags.

    For each room mode (see :class:`bulletrace.camera.CameraConfig`): with ``warp`` (the
    default) PyBullet holds no floor or walls, so the overhead includes painting them; the
    ``room_warp_speedup`` compares the two modes' full frames.
    """
    out = {}
    for width, height in sizes:
        key = f"{width}x{height}"
        for room in ("warp", "pybullet"):
            with World("flat", WorldConfig(camera=CameraConfig(width=width, height=height, room=room))) as w:
                cam = w.camera
                poses = _poses(w.track)
                mats = [cam.view_matrix(s.p, s.q) for s in poses]
                cam.render(poses[0].p, poses[0].q)  # warm-up
                # Interleave the two so load changes hit both alike.
                t_cam = t_raw = 0.0
                for k in range(frames):
                    s = poses[k % len(poses)]
                    t = time.perf_counter()
                    cam.render(s.p, s.q)
                    t_cam += time.perf_counter() - t
                    t = time.perf_counter()
                    pb.getCameraImage(width, height, mats[k % len(poses)], cam._proj, renderer=pb.ER_TINY_RENDERER,
                                      flags=pb.ER_NO_SEGMENTATION_MASK, shadow=0, physicsClientId=w.client)
                    t_raw += time.perf_counter() - t
            suffix = "" if room == "warp" else "_room_pybullet"
            out[f"camera_fps_{key}{suffix}"] = frames / t_cam
            out[f"raw_getCameraImage_fps_{key}{suffix}"] = frames / t_raw
            out[f"camera_overhead_{key}{suffix}"] = t_cam / t_raw - 1.0
        out[f"room_warp_speedup_{key}"] = out[f"camera_fps_{key}"] / out[f"camera_fps_{key}_room_pybullet"]
    return out


def bench_realtime(seconds: float = 10.0) -> dict:
    """Real-time factor of a hover flight through the rollout loop, camera off and at 15 Hz (400×300).

    The camera runs in both room modes (painted by default, and drawn by TinyRenderer).
    """
    out = {}
    for label, cam in (("no_camera", None), ("camera_15hz_400x300", CameraConfig()),
                       ("camera_15hz_400x300_room_pybullet", CameraConfig(room="pybullet"))):
        tr = load_track("flat")
        with World(tr, WorldConfig(camera=cam)) as w:
            start = QuadState.hover(tr.positions[0] - 5.0 * tr.normals[0], float(tr.yaws[0]))
            t = time.perf_counter()
            ep = rollout(w, _HoverPolicy(), initial_state=start,
                         config=RolloutConfig(duration=seconds, camera_hz=15.0 if cam else None))
            el = time.perf_counter() - t
        out[f"realtime_factor_{label}"] = (ep.t[-1] - ep.t[0]) / el
    return out


# ------------------------------------------------------------------ MPC solve times


@dataclass
class FlatSample:
    """States of a :class:`SinusoidReference` at times t (N,): the fields of :class:`bulletrace.trajectory.FlatState`
    but the jerk (units and frames as there)."""

    t: np.ndarray
    p: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    omega: np.ndarray
    thrust: np.ndarray


class SinusoidReference:
    """Flat reference p_i(t) = c_i + a_i sin(w_i t + φ_i), heading along the velocity.

    Attitude, thrust and body rates by differential flatness: c = |p̈ - g|, body z along
    p̈ - g, heading ψ along the horizontal velocity, ω from the jerk and ψ̇ (Faessler
    et al. 2018). Used by :func:`benchmark_mpc` and the MPC tests; the real laps live in
    :mod:`bulletrace.trajectory`. Units: m, s, rad; world frame z up.
    """

    def __init__(self, center, amplitude, freq, phase, yaw_fixed: float | None = None):
        self.c = np.asarray(center, dtype=float)
        self.a = np.asarray(amplitude, dtype=float)
        self.w = np.asarray(freq, dtype=float)
        self.phi = np.asarray(phase, dtype=float)
        self.yaw_fixed = yaw_fixed

    @classmethod
    def circle(cls, radius: float, speed: float, height: float = 2.0) -> SinusoidReference:
        w = speed / radius
        return cls((0, 0, height), (radius, radius, 0), (w, w, 0), (math.pi / 2, 0, 0))

    @classmethod
    def figure_eight(cls, size: float, w: float, height: float = 2.0) -> SinusoidReference:
        return cls((0, 0, height), (size, size / 2, 0), (w, 2 * w, 0), (0, 0, 0))

    @classmethod
    def hover(cls, position, yaw: float = 0.0) -> SinusoidReference:
        return cls(position, (0, 0, 0), (0, 0, 0), (0, 0, 0), yaw_fixed=yaw)

    def sample(self, t) -> FlatSample:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        arg = self.w * t[:, None] + self.phi
        sn, cs = np.sin(arg), np.cos(arg)
        p = self.c + self.a * sn
        v = self.a * self.w * cs
        acc = -self.a * self.w**2 * sn
        jerk = -self.a * self.w**3 * cs
        thrust_vec = acc + np.array([0.0, 0.0, GRAVITY])
        c = np.linalg.norm(thrust_vec, axis=1)
        zb = thrust_vec / c[:, None]
        if self.yaw_fixed is not None:
            yaw, yaw_rate = np.full(len(t), self.yaw_fixed), np.zeros(len(t))
        else:
            yaw = np.arctan2(v[:, 1], v[:, 0])
            yaw_rate = (v[:, 0] * acc[:, 1] - v[:, 1] * acc[:, 0]) / np.maximum(
                v[:, 0] ** 2 + v[:, 1] ** 2, 1e-9)
        zero = np.zeros(len(t))
        xc = np.stack([np.cos(yaw), np.sin(yaw), zero], axis=1)
        yc = np.stack([-np.sin(yaw), np.cos(yaw), zero], axis=1)
        # Faessler et al. 2018: x_B ∝ y_C × z_B, y_B = z_B × x_B, and the matching rates.
        xb = np.cross(yc, zb)
        n_ycz = np.linalg.norm(xb, axis=1)
        xb /= n_ycz[:, None]
        yb = np.cross(zb, xb)
        wx = -np.einsum("ij,ij->i", yb, jerk) / c
        wy = np.einsum("ij,ij->i", xb, jerk) / c
        wz = (yaw_rate * np.einsum("ij,ij->i", xc, xb) + wy * np.einsum("ij,ij->i", yc, zb)) / n_ycz
        q = rot_to_quat(np.stack([xb, yb, zb], axis=2))
        return FlatSample(t=t, p=p, q=q, v=v, a=acc, omega=np.stack([wx, wy, wz], axis=1),
                           thrust=c)


def simulate_model(state: np.ndarray, command: np.ndarray, duration: float, dt: float = 0.002,
                   rate_tau: float = 0.03, thrust_gain: float = 1.0) -> np.ndarray:
    """Hold ``command`` for ``duration`` s: RK4 steps of ``dt`` s of the MPC's model
    (:func:`bulletrace.control.mpc.model.model_rates`) as a plant.

    ``state`` (13,) = (p m world, q wxyz, v m/s world, ω rad/s body), returned advanced;
    ``command`` (4,) = (c m/s², ω_cmd rad/s body). The body rates follow the command with
    a first-order lag of ``rate_tau`` s (0: ω = ω_cmd at once, the MPC's own model); the
    thrust produced is ``thrust_gain`` · c (a model error). q is renormalised every step.
    """
    from bulletrace.control.mpc.model import model_rates  # CasADi loads only when this runs

    command = np.asarray(command, dtype=float)
    c = thrust_gain * command[0]

    def f(x: np.ndarray) -> np.ndarray:
        w = x[10:13]
        q_dot, v_dot = model_rates(x[3:7], c, w)
        w_dot = (command[1:] - w) / rate_tau if rate_tau > 0 else np.zeros(3)
        return np.concatenate([x[7:10], q_dot, v_dot, w_dot])

    x = np.array(state, dtype=float)
    if rate_tau <= 0:
        x[10:13] = command[1:]
    for _ in range(int(round(duration / dt))):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x[3:7] /= math.sqrt(float(x[3:7] @ x[3:7]))
    return x


def benchmark_mpc(n: int = 500, config: MPCConfig | None = None, warmup: int = 5) -> dict[str, Any]:
    """Time ``n`` closed-loop solves along an aggressive figure-eight.

    The reference is a figure-eight 20 m × 10 m flown at up to 13 m/s with up to
    ~18 m/s² horizontal acceleration (c up to ~20.5 m/s²). Between solves the model is
    simulated for 1/rate_hz s with a 30 ms body-rate lag. Only ``solve`` is timed
    (wall clock, this process, one thread). Returns median/p99/mean/max in ms, the
    failure count and the mean/max position error (m).
    """
    from bulletrace.control.mpc import MPCExpert
    expert = MPCExpert(config)
    cfg = expert.config
    ref = SinusoidReference.figure_eight(10.0, 0.92)
    s0 = ref.sample(0.0)
    x = np.concatenate([s0.p[0], s0.q[0], s0.v[0], s0.omega[0]])
    period = 1.0 / cfg.rate_hz
    times, errors = [], []
    t = 0.0
    for i in range(n + warmup):
        res = expert.solve(t, x, ref)
        if i >= warmup:
            times.append(res.solve_time_s)
            errors.append(float(np.linalg.norm(x[:3] - ref.sample(t).p[0])))
        x = simulate_model(x, res.command, period, dt=0.005)
        t += period
    ms = np.asarray(times) * 1e3
    return dict(median_ms=float(np.median(ms)), p99_ms=float(np.percentile(ms, 99)),
                mean_ms=float(ms.mean()), max_ms=float(ms.max()), n=int(n),
                failures=int(expert.failures), solver=cfg.solver, compiled=expert.compiled,
                mean_position_error_m=float(np.mean(errors)),
                max_position_error_m=float(np.max(errors)))


def bench_mpc(n: int = 500) -> dict:
    """MPC expert solve times along an aggressive figure-eight (see :func:`benchmark_mpc`)."""
    r = benchmark_mpc(n)
    return {f"mpc_{k}": v for k, v in r.items()}


def bench_expert_flight(lap: str = "train_00") -> dict:
    """Real-time factor of the MPC expert flying a reference lap, camera off and at 15 Hz (400×300).

    The camera runs in both room modes (painted by default, and drawn by TinyRenderer).
    """
    from bulletrace.collect import lap_dir
    from bulletrace.control.mpc import MPCExpert
    from bulletrace.trajectory import load_lap

    tr = load_track("flat")
    ref = load_lap(lap_dir("flat") / f"{lap}.csv", tr)
    out = {}
    for label, cam in (("no_camera", None), ("camera_15hz_400x300", CameraConfig()),
                       ("camera_15hz_400x300_room_pybullet", CameraConfig(room="pybullet"))):
        with World(tr, WorldConfig(camera=cam)) as w:
            expert = MPCExpert()
            t = time.perf_counter()
            ep = rollout(w, expert, reference=ref, config=RolloutConfig(camera_hz=15.0 if cam else None))
            el = time.perf_counter() - t
        out[f"expert_realtime_factor_{label}"] = (ep.t[-1] - ep.t[0]) / el
        out[f"expert_gates_{label}"] = ep.gates_passed
    return out


def bench_vision(frames: int = 60) -> dict:
    """Feature tracker ms per 400×300 frame along a lap, and one 400×300 attention map (25 samples)."""
    from bulletrace.collect import lap_dir
    from bulletrace.trajectory import load_lap
    from bulletrace.vision.attention_maps import attention_map
    from bulletrace.vision.features import FeatureTracker

    tr = load_track("flat")
    ref = load_lap(lap_dir("flat") / "train_00.csv", tr)
    with World(tr, WorldConfig(camera=CameraConfig())) as w:
        ts = ref.t0 + np.arange(frames) / 15.0
        s = ref.sample(ts)
        images = [w.camera.render(s.p[k], s.q[k]) for k in range(frames)]
        tracker = FeatureTracker(w.camera.K)
    times, counts = [], []
    for t, img in zip(ts, images):
        t0 = time.perf_counter()
        res = tracker.track(img, float(t))
        times.append(time.perf_counter() - t0)
        counts.append(len(res.ids))
    rng = np.random.default_rng(0)
    gaze = np.column_stack([rng.uniform(100, 300, 25), rng.uniform(80, 220, 25)])
    map_times = []
    for _ in range(200):
        t0 = time.perf_counter()
        attention_map(gaze, (300, 400))
        map_times.append(time.perf_counter() - t0)
    return {"tracker_ms_per_frame_400x300_median": 1e3 * float(np.median(times)),
            "tracker_ms_per_frame_400x300_p90": 1e3 * float(np.percentile(times, 90)),
            "tracker_features_median": float(np.median(counts)),
            "attention_map_ms_400x300_median": 1e3 * float(np.median(map_times))}


def bench_attention(frames: int = 20, steps: int = 6) -> dict:
    """Attention encoder: ms per 400×300 frame for the 475 features (one thread); training img/s."""
    import torch

    from bulletrace.vision.attention_net import AttentionEncoder, AttentionNet, AttentionNetConfig, kl_loss

    threads = torch.get_num_threads()
    out = {}
    try:
        torch.set_num_threads(1)
        rng = np.random.default_rng(0)
        batch = rng.integers(0, 255, (1, 300, 400, 3), dtype=np.uint8)
        for size in ((300, 400), (150, 200)):
            enc = AttentionEncoder(AttentionNet(AttentionNetConfig(input_size=size)).eval())
            enc(batch)
            times = []
            for _ in range(frames):
                t = time.perf_counter()
                enc(batch)
                times.append(time.perf_counter() - t)
            out[f"encoder_ms_per_frame_input_{size[0]}x{size[1]}"] = 1e3 * float(np.median(times))
        torch.set_num_threads(max(threads, 1))
        for size, bs in (((150, 200), 32), ((300, 400), 8)):
            net = AttentionNet(AttentionNetConfig(input_size=size)).to(memory_format=torch.channels_last)
            opt = torch.optim.Adam(net.parameters(), lr=2e-4)
            x = torch.rand(bs, 3, *size).contiguous(memory_format=torch.channels_last)
            target = torch.softmax(torch.randn(bs, size[0] * size[1]), 1).view(bs, 1, *size)
            for k in range(steps + 1):
                if k == 1:
                    t = time.perf_counter()
                opt.zero_grad()
                kl_loss(net(x), target).backward()
                opt.step()
            out[f"train_img_per_s_{size[0]}x{size[1]}_{threads}threads"] = steps * bs / (time.perf_counter() - t)
    finally:
        torch.set_num_threads(threads)
    return out


def _controller(branch: str, K: np.ndarray, attention_ckpt: str | None = None):
    """A DDA controller of ``branch`` with the CPU preset's sizes (weights untrained: speed only).

    The attention branch uses ``attention_ckpt`` (default ``runs/attention/best.pt`` if it
    exists), else a freshly initialised attention network at the CPU preset's 150×200 input.
    """
    from pathlib import Path

    import torch

    from bulletrace.control.controller import DDAController
    from bulletrace.control.dda import DDAConfig, DDANet
    from bulletrace.vision.attention_net import AttentionNet, AttentionNetConfig, make_checkpoint
    from bulletrace.vision.frontend import make_front_end

    torch.manual_seed(0)
    att = None
    if branch == "attention":
        path = attention_ckpt or "runs/attention/best.pt"
        att = path if Path(path).exists() else make_checkpoint(AttentionNet(AttentionNetConfig(input_size=(150, 200))))
    net = DDANet(DDAConfig(branch=branch, image_size=(60, 80)))
    return DDAController(net, make_front_end(branch, K, att, (60, 80)))


def bench_controllers(ticks: int = 60, lap: str = "test_00") -> dict:
    """Per control tick, for each branch: its front end on a fresh 400×300 frame plus the network
    (the worst tick: one with a new frame), median ms; frames rendered along a lap."""
    import torch

    from bulletrace.collect import lap_dir
    from bulletrace.trajectory import load_lap
    from bulletrace.types import Observation

    torch.set_num_threads(1)
    out: dict = {}
    with World("flat", WorldConfig(camera=CameraConfig(width=400, height=300))) as w:
        ref = load_lap(lap_dir("flat") / f"{lap}.csv", w.track)
        times = np.linspace(ref.t0, ref.t_end, ticks)
        states = [QuadState.from_array(np.concatenate([s.p[0], s.q[0], s.v[0], s.omega[0]]))
                  for s in (ref.sample(np.array([t])) for t in times)]
        frames = [w.render(s) for s in states]
        for branch in ("none", "tracks", "image", "attention"):
            ctrl = _controller(branch, w.camera.K)
            fe = ctrl.front_end
            if fe is not None:
                fe.reset(np.random.default_rng(0))
            ctrl.reset()
            dt = []
            for t, s, f in zip(times, states, frames):
                t0 = time.perf_counter()
                fo = fe(f, float(t)) if fe is not None else None
                ctrl.act(Observation(float(t), s.as_array(), ref, f, float(t), True, fo))
                dt.append(time.perf_counter() - t0)
            dt = np.array(dt[5:]) * 1e3
            out[f"{branch}_tick_ms_median"] = float(np.median(dt))
            out[f"{branch}_tick_ms_p90"] = float(np.percentile(dt, 90))
    out["targets_ms"] = {"none": 1.0, "tracks": 8.0, "image": 15.0, "attention": 20.0}
    return out


def bench_controller_flight(lap: str = "test_00", branch: str = "attention") -> dict:
    """A closed-loop flight of a DDA controller with the camera (400×300, 15 Hz): simulated
    seconds per wall second (the expert flies the 0.5 s lead-in, as in the evaluation)."""
    import torch

    from bulletrace.collect import lap_dir
    from bulletrace.control.mpc import MPCConfig, MPCExpert
    from bulletrace.control.rollouts import HandOver, flight_start
    from bulletrace.trajectory import load_lap

    torch.set_num_threads(1)
    with World("flat", WorldConfig(camera=CameraConfig(width=400, height=300))) as w:
        ref = load_lap(lap_dir("flat") / f"{lap}.csv", w.track)
        ctrl = _controller(branch, w.camera.K)
        policy = HandOver(MPCExpert(MPCConfig(rate_hz=25.0)), ctrl, ref.t0)
        t_start, x0 = flight_start(ref, 0.5, 0.0, 0.0, np.random.default_rng(0))
        t = time.perf_counter()
        ep = rollout(w, policy, ref, initial_state=x0, t0=t_start,
                     config=RolloutConfig(record_hz=25.0, camera_hz=15.0, keep_frames=False))
        wall = time.perf_counter() - t
    sim = float(ep.t[-1] - ep.t[0])
    return {"branch": branch, "sim_s": sim, "wall_s": wall, "realtime_factor": sim / wall, "target": 1.5,
            "note": "untrained weights: the flight may end early at a collision; the rate is what is measured"}


BENCHMARKS: dict[str, Callable[[], dict]] = {
    "physics": bench_physics,
    "camera": bench_camera,
    "realtime": bench_realtime,
    "mpc": bench_mpc,
    "expert_flight": bench_expert_flight,
    "vision": bench_vision,
    "attention": bench_attention,
    "controllers": bench_controllers,
    "controller_flight": bench_controller_flight,
}
