"""Speed benchmarks behind ``bulletrace bench``; every figure is measured, none asserted.

Each benchmark returns a flat dict of numbers. Run on one core (the tool pins the
process) so figures compare with the targets in the issues.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np
import pybullet as pb

from bulletrace.bench.allocator import bench_allocator
from bulletrace.bench.estimator import bench_estimator
from bulletrace.bench.floor import bench_floor
from bulletrace.bench.mpc import bench_mpc
from bulletrace.bench.pool import bench_pool
from bulletrace.bench.render import bench_render
from bulletrace.bench.training import bench_training
from bulletrace.control.mpc import MPCConfig, MPCExpert
from bulletrace.flights.policy_flights import HandOver, flight_start
from bulletrace.flights.rollout import Observation, RolloutConfig, rollout
from bulletrace.geometry import GRAVITY, quat_to_pybullet
from bulletrace.sim.camera import CameraConfig
from bulletrace.sim.track import load_track
from bulletrace.sim.world import QuadState, World, WorldConfig
from bulletrace.trajectory import lap_dir, load_lap
from bulletrace.vision.attention.maps import attention_map
from bulletrace.vision.features import FeatureTracker
from bulletrace.vision.frontend import make_front_end


class _HoverPolicy:
    """Constant hover command (a :class:`bulletrace.flights.rollout.Policy`)."""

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


def bench_camera(sizes=((200, 150), (400, 300), (800, 600)), frames: int = 30) -> dict:
    """FPV frames/s beside a raw getCameraImage of the same PyBullet scene, matrices, size and flags.

    For each room mode (see :class:`bulletrace.sim.camera.CameraConfig`): with ``warp`` (the
    default) PyBullet holds no floor or walls, so the overhead includes painting them; the
    ``room_warp_speedup`` compares the two modes' full frames.
    """
    out = {}
    for width, height in sizes:
        key = f"{width}x{height}"
        for room in ("warp", "pybullet"):
            with World("flat", WorldConfig(camera=CameraConfig(width=width, height=height, room=room))) as w:
                cam = w.require_camera()
                poses = _poses(w.track)
                mats = [cam.view_matrix(s.p, s.q) for s in poses]
                cam.render(poses[0].p, poses[0].q)  # warm-up
                # Interleave the two so load changes hit both alike.
                t_cam = t_raw = 0.0
                for k in range(frames):
                    s = poses[k % len(poses)]
                    # the drone's body at the pose, behind its camera, as in a flight (untimed)
                    pb.resetBasePositionAndOrientation(w.quad, s.p.tolist(), quat_to_pybullet(s.q),
                                                       physicsClientId=w.client)
                    t = time.perf_counter()
                    cam.render(s.p, s.q)
                    t_cam += time.perf_counter() - t
                    t = time.perf_counter()
                    pb.getCameraImage(width, height, mats[k % len(poses)], cam.projection, renderer=pb.ER_TINY_RENDERER,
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


def bench_expert_flight(lap: str = "train_00") -> dict:
    """Real-time factor of the MPC expert flying a reference lap, camera off and at 15 Hz: 400×300
    in both room modes (painted by default, and drawn by TinyRenderer), and 200×150 (the attention
    encoder's input in the CPU preset: a flight rendering only what that consumer reads).
    """
    tr = load_track("flat")
    ref = load_lap(lap_dir("flat") / f"{lap}.csv", tr)
    out = {}
    for label, cam in (("no_camera", None), ("camera_15hz_400x300", CameraConfig()),
                       ("camera_15hz_400x300_room_pybullet", CameraConfig(room="pybullet")),
                       ("camera_15hz_200x150", CameraConfig(width=200, height=150))):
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
    tr = load_track("flat")
    ref = load_lap(lap_dir("flat") / "train_00.csv", tr)
    with World(tr, WorldConfig(camera=CameraConfig())) as w:
        ts = ref.t0 + np.arange(frames) / 15.0
        s = ref.sample(ts)
        images = [w.render_pose(s.p[k], s.q[k]) for k in range(frames)]
        tracker = FeatureTracker(w.require_camera().K)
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

    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.vision.attention.encoder import AttentionEncoder
    from bulletrace.vision.attention.net import AttentionNet, AttentionNetConfig, kl_loss

    threads = torch.get_num_threads()
    out = {}
    try:
        torch.set_num_threads(1)
        rng = np.random.default_rng(0)
        batch = rng.integers(0, 255, (1, 300, 400, 3), dtype=np.uint8)
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.vision.inference import onnxruntime_available

        runtimes = ("torch", "onnxruntime", "onnxruntime-int8") if onnxruntime_available() else ("torch",)
        for size in ((300, 400), (150, 200)):
            net = AttentionNet(AttentionNetConfig(input_size=size)).eval()
            for runtime in runtimes:  # PyTorch eager and ONNX Runtime (vision.inference), same weights
                enc = AttentionEncoder(net, runtime=runtime)
                enc(batch)
                times = []
                for _ in range(frames):
                    t = time.perf_counter()
                    enc(batch)
                    times.append(time.perf_counter() - t)
                suffix = "" if runtime == "torch" else "_" + runtime.replace("-", "_")
                out[f"encoder_ms_per_frame_input_{size[0]}x{size[1]}{suffix}"] = 1e3 * float(np.median(times))
        torch.set_num_threads(max(threads, 1))
        for size, bs in (((150, 200), 32), ((300, 400), 8)):
            net = cast(Any, AttentionNet(AttentionNetConfig(input_size=size))).to(
                memory_format=torch.channels_last)  # torch's stub lacks memory_format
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


def _controller(branch: str, K: np.ndarray, attention_ckpt: str | None = None, runtime: str | None = None,
                net_runtime: str = "auto"):
    """A DDA controller of ``branch`` with the CPU preset's sizes (weights untrained: speed only; the
    attention encoder runs where ``AttentionEncoder``'s default runtime puts it unless ``runtime``
    names one, the network where ``net_runtime`` does, :class:`DDAController`).

    The attention branch uses ``attention_ckpt`` (default ``runs/attention/best.pt`` if it
    exists), else a freshly initialised attention network at the CPU preset's 150×200 input.
    """
    import torch

    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.control.controller import DDAController
    from bulletrace.control.dda import DDAConfig, DDANet
    from bulletrace.vision.attention.net import AttentionNet, AttentionNetConfig, make_checkpoint

    torch.manual_seed(0)
    att: Any = None
    if branch == "attention":
        path = attention_ckpt or "runs/attention/best.pt"
        att = path if Path(path).exists() else make_checkpoint(AttentionNet(AttentionNetConfig(input_size=(150, 200))))
        if runtime is not None:  # the encoder in another runtime than AttentionEncoder's default
            # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
            from bulletrace.vision.attention.encoder import AttentionEncoder
            from bulletrace.vision.attention.net import model_from_checkpoint

            att = AttentionEncoder(model_from_checkpoint(att), runtime=runtime)
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.learning.dagger_config import PRESETS

    cpu = PRESETS["cpu"]  # the CPU preset's input (image: 30×40)
    h, w = cpu["per_branch"].get(branch, {}).get("net", {}).get("image_size", cpu["net"]["image_size"])
    size = (int(h), int(w))
    net = DDANet(DDAConfig(branch=cast(Any, branch), image_size=size))  # validated by DDAConfig
    return DDAController(net, make_front_end(branch, K, att, size), runtime=net_runtime)


def _tick_frames(world: World, lap: str, ticks: int, camera_hz: float | None = 15.0
                 ) -> tuple[Any, np.ndarray, list[QuadState], list[np.ndarray]]:
    """The reference ``lap``, ``ticks`` times along it, the states there and the world camera's frames:
    consecutive frames at ``camera_hz`` from the lap's start (what a flight's front end sees), or
    with None spread evenly over the whole lap (~0.2 s apart: larger image motion).
    """
    ref = load_lap(lap_dir("flat") / f"{lap}.csv", world.track)
    if camera_hz is None:
        times = np.linspace(ref.t0, ref.t_end, ticks)
    else:
        times = ref.t0 + np.arange(ticks) / camera_hz
        times = times[times <= ref.t_end]
    states = [QuadState.from_array(np.concatenate([s.p[0], s.q[0], s.v[0], s.omega[0]]))
              for s in (ref.sample(np.array([t])) for t in times)]
    return ref, times, states, [world.render(s) for s in states]


def _ticks(ctrl: Any, ref: Any, times: np.ndarray, states: list[QuadState], frames: list[np.ndarray]) -> np.ndarray:
    """Seconds of each tick: the controller's front end on the tick's frame, then its network."""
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
    return np.array(dt)


# (label, branch, encoder runtime or None for the default, network runtime, frame (w, h)).
_TICKS = (("none", "none", None, "auto", (400, 300)), ("none_net_torch", "none", None, "torch", (400, 300)),
          ("tracks", "tracks", None, "auto", (400, 300)), ("tracks_net_torch", "tracks", None, "torch", (400, 300)),
          ("image", "image", None, "auto", (400, 300)), ("image_net_torch", "image", None, "torch", (400, 300)),
          ("attention", "attention", None, "auto", (400, 300)),
          ("attention_net_torch", "attention", None, "torch", (400, 300)),
          ("attention_onnxruntime_int8", "attention", "onnxruntime-int8", "auto", (400, 300)),
          ("attention_input_size", "attention", None, "auto", (200, 150)),
          ("attention_onnxruntime_int8_input_size", "attention", "onnxruntime-int8", "auto", (200, 150)))


def bench_controllers(ticks: int = 120, lap: str = "test_00") -> dict:
    """Per control tick, for each branch: its front end on a fresh frame plus the network (the
    worst tick: one with a new frame), median ms; consecutive frames at 15 Hz along a lap (8 s),
    rendered at 400×300 or, for the ``*_input_size`` rows, at the attention encoder's 150×200
    input (no resize). The ``*_net_torch`` rows run the network in PyTorch eager instead of the
    default ONNX Runtime; ``tracks_spread``: 60 frames spread over the whole lap (the issue's first
    measurement: frames ~0.2 s apart, so more image motion for the tracker than a flight has).
    """
    import torch

    torch.set_num_threads(1)
    out: dict = {}
    for size in sorted({row[4] for row in _TICKS}, reverse=True):
        with World("flat", WorldConfig(camera=CameraConfig(width=size[0], height=size[1]))) as w:
            ref, times, states, frames = _tick_frames(w, lap, ticks)
            for label, branch, runtime, net_runtime, row_size in _TICKS:
                if row_size != size:
                    continue
                ctrl = _controller(branch, w.require_camera().K, runtime=runtime, net_runtime=net_runtime)
                ms = _ticks(ctrl, ref, times, states, frames)[5:] * 1e3
                out[f"{label}_tick_ms_median"] = float(np.median(ms))
                out[f"{label}_tick_ms_p90"] = float(np.percentile(ms, 90))
            if size == (400, 300):
                ref, times, states, frames = _tick_frames(w, lap, 60, camera_hz=None)
                ms = _ticks(_controller("tracks", w.require_camera().K), ref, times, states, frames)[5:] * 1e3
                out["tracks_spread_tick_ms_median"] = float(np.median(ms))
                out["tracks_spread_tick_ms_p90"] = float(np.percentile(ms, 90))
    out["targets_ms"] = {"none": 1.0, "tracks": 8.0, "image": 6.0, "attention": 10.0}  # per-tick budgets
    return out


def profile_tick(branch: str, ticks: int = 80, top: int = 15, lap: str = "test_00") -> dict:
    """Where a ``branch`` controller's tick goes (cProfile over the :func:`bench_controllers` loop):
    the ``top`` functions by own time, each with its calls per tick and ms per tick (own and cumulative).
    """
    import cProfile
    import pstats

    import torch

    torch.set_num_threads(1)
    with World("flat", WorldConfig(camera=CameraConfig(width=400, height=300))) as w:
        ref, times, states, frames = _tick_frames(w, lap, ticks)
        ctrl = _controller(branch, w.require_camera().K)
        _ticks(ctrl, ref, times[:5], states[:5], frames[:5])  # warm-up
        prof = cProfile.Profile()
        prof.enable()
        total = float(_ticks(ctrl, ref, times, states, frames).sum())
        prof.disable()
    stats = cast(Any, pstats.Stats(prof)).stats  # pstats' stub lacks the table
    rows = sorted(stats.items(), key=lambda kv: -kv[1][2])[:top]
    return {"branch": branch, "ticks": ticks, "tick_ms_mean": 1e3 * total / ticks,
            "functions": [{"function": f"{Path(k[0]).name}:{k[1]}({k[2]})", "calls_per_tick": v[1] / ticks,
                           "own_ms_per_tick": 1e3 * v[2] / ticks, "cumulative_ms_per_tick": 1e3 * v[3] / ticks}
                          for k, v in rows]}


def controller_flight(lap: str = "test_00", branch: str = "attention", size: tuple[int, int] = (400, 300),
                      runtime: str | None = None) -> dict:
    """A DDA controller's flight with the camera (``size`` = (w, h) px, 15 Hz): simulated seconds
    per wall second; ``runtime``: the attention encoder's, when not its default.

    The controller (untrained weights) acts on every tick and frame, its front end included, but
    the expert's commands are flown (as in a DAgger flight), so the whole lap is timed whatever the
    weights do; the expert's 25 Hz solves add ~2 % of a simulated second. Exports and sessions are
    made in an untimed 0.3 s flight first.
    """
    import torch


    torch.set_num_threads(1)
    with World("flat", WorldConfig(camera=CameraConfig(width=size[0], height=size[1]))) as w:
        ref = load_lap(lap_dir("flat") / f"{lap}.csv", w.track)
        ctrl = _controller(branch, w.require_camera().K, runtime=runtime)
        policy = HandOver(MPCExpert(MPCConfig(rate_hz=25.0)), ctrl, ref.t_end + 1.0)
        t_start, x0 = flight_start(ref, 0.5, 0.0, 0.0, np.random.default_rng(0))
        rollout(w, policy, ref, initial_state=x0, t0=t_start, config=RolloutConfig(
            duration=0.3, record_hz=25.0, camera_hz=15.0, keep_frames=False))  # warm-up: exports, sessions
        t = time.perf_counter()
        ep = rollout(w, policy, ref, initial_state=x0, t0=t_start,
                     config=RolloutConfig(record_hz=25.0, camera_hz=15.0, keep_frames=False))
        wall = time.perf_counter() - t
    sim = float(ep.t[-1] - ep.t[0])
    return {"sim_s": sim, "wall_s": wall, "realtime_factor": sim / wall}


def bench_controller_flight(lap: str = "test_00", branch: str = "attention") -> dict:
    """:func:`controller_flight` with the camera at 400×300, and at 200×150 (the attention encoder's
    input: nothing rendered that it does not read) with the encoder in float32 and in 8 bits.
    """
    out: dict = {"branch": branch, "target": 3.0,
                 "note": "untrained weights acting beside the expert, whose commands are flown: the rate is measured"}
    for label, size, runtime in (("400x300", (400, 300), None), ("200x150", (200, 150), None),
                                 ("200x150_onnxruntime_int8", (200, 150), "onnxruntime-int8")):
        for key, value in controller_flight(lap, branch, size, runtime).items():
            out[f"{key}_{label}"] = value
    return out


BENCHMARKS: dict[str, Callable[[], dict]] = {
    "physics": bench_physics,
    "camera": bench_camera,
    "render": bench_render,
    "realtime": bench_realtime,
    "mpc": bench_mpc,
    "expert_flight": bench_expert_flight,
    "vision": bench_vision,
    "attention": bench_attention,
    "controllers": bench_controllers,
    "controller_flight": bench_controller_flight,
    "training": bench_training,
    "floor": bench_floor,
    "allocator": bench_allocator,
    "pool": bench_pool,
    "estimator": bench_estimator,
}
