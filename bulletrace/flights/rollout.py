"""The one rollout loop: fly a policy in the world, on the simulation clock.

Every flight in bulletrace — data collection, DAgger, evaluation, the demo — goes
through :func:`rollout`. Callers differ only in the policy that acts, whether an
expert labels the flight (and may take over, see ``mixer``), and what they do with
the returned :class:`Episode`.

Components run at their own rates on the physics clock (rates are configuration):
the camera renders at ``camera_hz``, the acting policy runs at its ``rate_hz``, the
expert at its own ``rate_hz``, and the state is recorded at ``record_hz``. Each tick
falls on the physics step nearest its ideal time; the command is held between
policy updates.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bulletrace.config import STATE_SOURCES
from bulletrace.sim.world import QuadState, World
from bulletrace.trajectory import reference_state
from bulletrace.types import Episode, FrontEnd, Mixer, Observation, Policy

__all__ = ["Episode", "FrontEnd", "Mixer", "Observation", "Policy", "RolloutConfig", "STATE_SOURCES", "rollout"]


@dataclass
class RolloutConfig:
    """Rates (Hz, simulation clock) and limits of one flight."""

    duration: float | None = None  # s; default: the reference's end, else 20 s
    record_hz: float = 100.0
    camera_hz: float | None = 15.0  # None: no frames (also when the world has no camera)
    keep_frames: bool = True  # store frames in the episode (else only pass them to the policy)
    stop_on_done: bool = True  # stop at a collision or when the lap is complete
    extra_time: float = 0.0  # s flown after the reference ends (evaluation can use it)
    # s flown on after the lap is complete (a video that shows the finish); the episode's events
    # are those at the finish (a crash after it is recorded as ``collision_after_finish``).
    finish_hold_s: float = 0.0
    # Replay the reference kinematically instead of flying: the drone is placed on the
    # reference pose at every tick (how the paper rendered the pilots' laps for the
    # attention dataset). The policy still runs (its commands are recorded).
    kinematic: bool = False
    # What the policy and the expert see as the state: the simulator's ``ground_truth``, or the
    # drone's own ``estimate`` (simulated IMU + pose sensor fused by the EKF at every physics
    # step, bulletrace.estimation.ekf.OnboardEstimator; ``sensors`` None: the defaults). The
    # episode records both (``state`` true, ``estimate`` estimated). ``onboard``: the state the
    # drone's own sensors give, the simulated IMU and the front end's gate detections against the
    # known track (bulletrace.estimation.onboard), started from the reference's start; nothing else
    # of the simulator reaches the policy, the next gate included.
    state_source: str = "ground_truth"
    sensors: Any = None

    def validate(self, physics_hz: float, rates: dict[str, float | None]) -> None:
        """Every rate must be positive and at most the physics rate; raises ValueError."""
        for name, rate in {"record_hz": self.record_hz, "camera_hz": self.camera_hz, **rates}.items():
            if rate is None and name == "camera_hz":
                continue
            if rate is None or not (0 < rate <= physics_hz):
                raise ValueError(f"rollout: {name} = {rate!r}: expected a rate in (0, {physics_hz}] Hz "
                                 "(the physics rate)")
        if self.duration is not None and not self.duration > 0:
            raise ValueError(f"rollout: duration = {self.duration!r}: expected a positive time in s")
        if self.state_source not in STATE_SOURCES:
            raise ValueError(f"rollout: state_source = {self.state_source!r}: expected one of "
                             f"{', '.join(STATE_SOURCES)}")
        if self.state_source != "ground_truth" and self.kinematic:
            raise ValueError("rollout: a kinematic replay has no sensors: state_source must be ground_truth")
        if not 0 <= self.finish_hold_s <= 10:
            raise ValueError(f"rollout: finish_hold_s = {self.finish_hold_s!r}: expected a time in [0, 10] s")


def _ticks(rate: float | None, physics_hz: float, n_steps: int) -> list[int]:
    if not rate:
        return []
    period = physics_hz / rate
    # Nearest physics step, halves rounded up (Python's round() goes to even and could repeat ticks).
    return [int(math.floor(k * period + 0.5)) for k in range(int(math.floor(n_steps / period + 1e-9)) + 1)]


class _Schedule:
    """The physics steps at which each component (camera, policy, expert, record) is due."""

    def __init__(self, rates: dict[str, float | None], physics_hz: float, n_total: int):
        self.ticks = {name: _ticks(rate, physics_hz, n_total) for name, rate in rates.items()}
        self.next = {name: 0 for name in rates}
        self.n_total = n_total

    def due(self, name: str, step: int) -> bool:
        ticks, k = self.ticks[name], self.next[name]
        return k < len(ticks) and ticks[k] == step

    def done(self, name: str) -> None:
        self.next[name] += 1

    def next_step(self) -> int:
        """The next physics step at which anything is due (or the end of the flight)."""
        upcoming = [t[self.next[k]] for k, t in self.ticks.items() if self.next[k] < len(t)]
        return min([self.n_total] + upcoming)


#: The parts of a flight whose wall time ``Episode.wall_s`` reports (s): rendering the
#: frames, the front end on them, the policy's and the expert's (labelling) ticks, physics
#: (with the estimator's sensors).
WALL_PARTS = ("render", "front_end", "policy", "expert", "physics")


@dataclass
class _Held:
    """What the loop holds between ticks: the latest frame and front-end output, and the
    executed, policy's and expert's commands with the expert's bookkeeping.
    """

    image: np.ndarray | None = None
    image_t: float | None = None
    new_image: bool = False
    front_end: dict[str, np.ndarray] | None = None
    cmd: np.ndarray = field(default_factory=lambda: np.array([9.81, 0.0, 0.0, 0.0]))  # hover until the first tick
    policy_cmd: np.ndarray = field(default_factory=lambda: np.array([9.81, 0.0, 0.0, 0.0]))
    expert_cmd: np.ndarray = field(default_factory=lambda: np.full(4, np.nan))
    expert_acting: bool = False
    expert_ok: bool = False
    fresh_step: int = -1  # the step of the expert's latest label


class _Recorder:
    """The episode's rows (at ``record_hz`` and where the flight ends) and frames, as flown."""

    ROWS = ("t", "state", "reference", "command", "expert_command", "policy_command", "expert_acting",
            "label_fresh", "solve_ok", "estimate")

    def __init__(self, reference: Any, estimator: Any, keep_frames: bool):
        self.reference, self.estimator, self.keep_frames = reference, estimator, keep_frames
        self.rows: dict[str, list] = {k: [] for k in self.ROWS}
        self.frames: list[np.ndarray] = []
        self.frame_t: list[float] = []
        self.front_end: list[dict[str, np.ndarray]] = []

    def row(self, t: float, step: int, state: QuadState, held: _Held) -> None:
        r = self.rows
        r["t"].append(t)
        r["state"].append(state.as_array())
        r["reference"].append(reference_state(self.reference, t) if self.reference is not None
                              else np.full(13, np.nan))
        r["command"].append(np.array(held.cmd, dtype=float))
        r["expert_command"].append(held.expert_cmd.copy())
        r["policy_command"].append(held.policy_cmd.copy())
        r["expert_acting"].append(bool(held.expert_acting))
        r["label_fresh"].append(held.fresh_step == step)
        r["solve_ok"].append(bool(held.expert_ok))
        if self.estimator is not None:
            r["estimate"].append(self.estimator.state())

    def frame(self, t: float, image: np.ndarray, front_end: dict[str, np.ndarray] | None) -> None:
        self.frame_t.append(t)
        if self.keep_frames:
            self.frames.append(image)
        if front_end is not None:
            self.front_end.append(front_end)

    def episode(self, events: dict[str, Any], labelled: bool, meta: dict[str, Any]) -> Episode:
        arr = {k: np.array(v) for k, v in self.rows.items()}
        fe = self.front_end
        return Episode(
            t=arr["t"], state=arr["state"].reshape(-1, 13), reference=arr["reference"].reshape(-1, 13),
            command=arr["command"].reshape(-1, 4), expert_command=arr["expert_command"].reshape(-1, 4),
            policy_command=arr["policy_command"].reshape(-1, 4), expert_acting=arr["expert_acting"].astype(bool),
            label_fresh=arr["label_fresh"].astype(bool), solve_ok=arr["solve_ok"].astype(bool) & labelled,
            frame_t=np.array(self.frame_t), frames=np.stack(self.frames) if self.frames else None, events=events,
            front_end={k: np.stack([o[k] for o in fe]) for k in fe[0]} if fe else {},
            estimate=arr["estimate"].reshape(-1, 13) if self.estimator is not None else None, meta=meta)


class _Onboard:
    """``state_source: onboard``: the simulated IMU (:class:`bulletrace.sim.sensors.Imu`, sensing the
    true motion as a sensor does) feeding :class:`~bulletrace.estimation.onboard.InertialGateEstimator`,
    which sees nothing else but the front end's gate detections and the known start.
    """

    def __init__(self, world: World, start: np.ndarray, t0: float, sensors: Any, rng: np.random.Generator,
                 without: str = ""):
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.estimation.onboard import InertialGateEstimator
        from bulletrace.sim.sensors import Imu, SensorConfig, StepAcceleration

        sensors = sensors or SensorConfig()
        self.imu = Imu(sensors.imu, rng)
        self.imu.reset(rng, t0)
        self.use_gates, self.use_imu = without != "gates", without != "odometry"
        self.estimator = InertialGateEstimator(world.track, sensors, odometry=self.use_imu)
        self.estimator.reset(t0, start)
        # The sensor's side: the true velocity at the start (the estimator's side starts from the plan;
        # starting the sensor there too would show it the start's perturbation as one step's spike).
        self.accel = StepAcceleration(world.state().v, t0)

    def observe(self, t: float, true_state: np.ndarray) -> None:
        """The IMU senses the true motion of the physics step that ended at ``t`` (s)."""
        sample = self.imu.update(t, true_state[3:7], self.accel(t, true_state[7:10]), true_state[10:13])
        if sample is not None:
            self.estimator.predict(sample if self.use_imu else None, sample.t, sample.dt)

    def observe_frame(self, front_end: dict[str, np.ndarray] | None) -> None:
        """A frame's gate detection, if the front end has a gate detector."""
        if self.use_gates and front_end is not None and "gate" in front_end:
            self.estimator.observe_gate(front_end["gate"], bool(front_end["gate_visible"]))

    @property
    def next_gate(self) -> int:
        """The gate the estimator believes is next (from p̂'s crossings, not the race's)."""
        return self.estimator.next_gate

    def state(self) -> np.ndarray:
        """The estimate (13,)."""
        return self.estimator.state()


def _truth_for_policy(state: QuadState) -> np.ndarray:
    """The simulator's true state, given to the policy on ``ground_truth`` (the one place it is)."""
    return state.as_array()


def _true_next_gate(world: World) -> int:
    """The race's true next gate, given to the policy unless the state is onboard (the one place it is)."""
    return int(world.race.next_gate)


def _start_estimator(cfg: RolloutConfig, world: World, rng: np.random.Generator | None, reference: Any = None,
                     t0: float = 0.0) -> Any:
    """The on-board EKF for ``state_source: estimate`` (started at the true state), the onboard
    estimator for ``onboard`` (started at the reference's start: the drone knows its start pad, not
    the protocol's perturbation of it), None on ground truth.
    """
    if cfg.state_source.startswith("onboard"):
        if reference is None:
            raise ValueError("rollout: state_source onboard starts from the reference's start: give a reference")
        sensor_rng = np.random.default_rng((rng if rng is not None else np.random.default_rng(0)).integers(2**63))
        return _Onboard(world, reference_state(reference, t0), t0, cfg.sensors, sensor_rng,
                        cfg.state_source.removeprefix("onboard").removeprefix("_without_"))
    if cfg.state_source != "estimate":
        return None
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.estimation.ekf import OnboardEstimator

    estimator = OnboardEstimator(cfg.sensors)
    sensor_rng = np.random.default_rng((rng if rng is not None else np.random.default_rng(0)).integers(2**63))
    estimator.reset(world.t, world.state().as_array(), sensor_rng)
    return estimator


def _capture_frame(world: World, t: float, held: _Held, front_end: FrontEnd | None, recorder: _Recorder,
                   on_frame: Callable[[float, np.ndarray], None] | None, wall: dict[str, float]) -> QuadState:
    """Render the FPV frame, run the front end on it, record both; returns the state it was taken at.

    ``wall``: the seconds spent rendering and in the front end are added to it.
    """
    state = world.state()
    t_wall = time.perf_counter()
    image = world.require_camera().render(state.p, state.q)
    t_render = time.perf_counter()
    wall["render"] += t_render - t_wall
    image.flags.writeable = False  # shared by the policy and the episode: nobody edits it
    held.image, held.image_t, held.new_image = image, t, True
    if front_end is not None:
        held.front_end = {k: np.asarray(v) for k, v in front_end(image, t).items()}
        for v in held.front_end.values():
            v.flags.writeable = False
        wall["front_end"] += time.perf_counter() - t_render
    recorder.frame(t, image, held.front_end if front_end is not None else None)
    if on_frame is not None:
        on_frame(t, image)
    return state


def _act(t: float, step: int, seen: np.ndarray, reference: Any, held: _Held, policy: Policy,
         expert: Policy | None, mixer: Mixer | None, act_policy: bool, act_expert: bool, next_gate: int,
         wall: dict[str, float], onboard: bool = False) -> None:
    """The policy's and/or the expert's tick on what they see (``seen``: the true or estimated
    state), and the mixer's choice of the executed command; their seconds are added to ``wall``.
    """
    obs = Observation(t, seen, reference, held.image, held.image_t, held.new_image, held.front_end, held.cmd.copy(),
                      next_gate, onboard)
    t_wall = time.perf_counter()
    if act_policy:
        held.policy_cmd = np.asarray(policy.act(obs), dtype=float)
        held.new_image = False
    t_policy = time.perf_counter()
    wall["policy"] += t_policy - t_wall
    if act_expert:
        # The expert flying itself (expert is policy) is asked once per tick.
        held.expert_cmd = (held.policy_cmd.copy() if expert is policy
                           else np.asarray(expert.act(obs), dtype=float))  # type: ignore[union-attr]
        held.expert_ok = bool(getattr(expert, "last_success", True))
        held.fresh_step = step
        wall["expert"] += time.perf_counter() - t_policy
    if mixer is not None:
        cmd, held.expert_acting = mixer(t, held.policy_cmd, held.expert_cmd if expert is not None else None, obs)
        held.cmd = np.asarray(cmd, dtype=float)
    else:
        held.cmd, held.expert_acting = held.policy_cmd, policy is expert


def _advance(world: World, cfg: RolloutConfig, cmd: np.ndarray, steps: int, t_next: float, reference: Any,
             estimator: Any) -> Any:
    """Move the world ``steps`` physics steps: replayed, flown, or flown one step at a time while
    the sensors sample every step. Returns the world's StepInfo.
    """
    if cfg.kinematic:
        return world.teleport(QuadState.from_array(reference_state(reference, t_next)), t_next)
    if estimator is None:
        return world.step(cmd, steps)
    info = world.info()
    for _ in range(steps):
        info = world.step(cmd, 1)
        estimator.observe(world.t, world.state().as_array())
        if info.collision is not None or info.lap_complete:
            break
    return info


def _final_events(info: Any, finish: tuple[float, dict] | None, policy: Policy, expert: Policy | None) -> dict:
    events = info.as_dict()
    if finish is not None and events.get("collision") is not None:  # a crash while holding after the finish
        events = {**finish[1], "collision_after_finish": events["collision"]}
    events.pop("new_gates", None)
    for who, p in (("policy", policy), ("expert", expert)):
        failures = getattr(p, "failures", None)
        if failures is not None:
            events[f"{who}_failures"] = int(failures)
    return events


def _start(world: World, policy: Policy, reference: Any, expert: Policy | None, initial_state: QuadState | None,
           t0: float | None, cfg: RolloutConfig, front_end: FrontEnd | None, rng: np.random.Generator | None
           ) -> tuple[float, float, int, _Schedule, FrontEnd | None, bool]:
    """Reset the world, the policies and the front end for a flight; returns (t0 s, duration s,
    physics steps, the components' schedule, the front end that runs on the frames, whether
    frames are rendered).
    """
    if t0 is None:
        t0 = float(getattr(reference, "t0", 0.0)) if reference is not None else 0.0
    if initial_state is None and reference is not None:
        initial_state = QuadState.from_array(reference_state(reference, t0))
    world.reset(initial_state, t=t0)
    duration = cfg.duration
    if duration is None:
        duration = (float(reference.t_end) - t0 if reference is not None else 20.0) + cfg.extra_time
    hz = world.cfg.physics_hz
    cfg.validate(hz, {"policy.rate_hz": policy.rate_hz,
                      **({"expert.rate_hz": expert.rate_hz} if expert is not None else {})})
    if cfg.kinematic and reference is None:
        raise ValueError("a kinematic replay needs a reference")
    n_total = int(round(duration * hz))
    use_camera = bool(world.camera is not None and cfg.camera_hz)
    if front_end is None:
        front_end = getattr(policy, "front_end", None)
    if front_end is not None and not use_camera:
        raise ValueError(f"front end '{front_end.name}' needs the camera: give the world a CameraConfig "
                         "and the rollout a camera_hz")
    schedule = _Schedule({"camera": cfg.camera_hz if use_camera else None, "policy": policy.rate_hz,
                          "expert": expert.rate_hz if expert is not None else None, "record": cfg.record_hz},
                         hz, n_total)
    policy.reset()
    if expert is not None and expert is not policy:
        expert.reset()
    if front_end is not None:
        front_end.reset(rng if rng is not None else np.random.default_rng(0))
    return t0, duration, n_total, schedule, front_end, use_camera


def _nearing_the_arena_edge(world: World, warn_s: float = 0.3, margin_m: float = 0.5) -> bool:
    """Whether the drone will leave the arena within ``warn_s`` at its velocity (or is within
    ``margin_m`` of a wall): a finish hold ends there rather than fly the video into the wall.
    """
    s = world.state()
    ahead = s.p + warn_s * s.v
    a = world.track.arena
    lo, hi = np.asarray(a.low, dtype=float) + margin_m, np.asarray(a.high, dtype=float) - margin_m
    return bool(np.any(ahead < lo) or np.any(ahead > hi) or np.any(s.p < lo) or np.any(s.p > hi))


def rollout(world: World, policy: Policy, reference: Any = None, expert: Policy | None = None,
            initial_state: QuadState | None = None, t0: float | None = None,
            config: RolloutConfig | None = None, mixer: Mixer | None = None,
            on_frame: Callable[[float, np.ndarray], None] | None = None,
            front_end: FrontEnd | None = None, rng: np.random.Generator | None = None) -> Episode:
    """Fly ``policy`` in ``world`` and record the flight.

    Args:
        world: the world; it is reset to ``initial_state`` (default: the reference's
            state at ``t0``, else the track's start).
        policy: acts at ``policy.rate_hz``; its command is executed unless ``mixer``
            picks the expert's.
        reference: a lap with ``sample(t)`` (see :mod:`bulletrace.trajectory`); the
            flight runs on the reference's clock from ``t0`` (default its start).
        initial_state: where the flight starts (default: the reference's state at ``t0``).
        t0: the start time on the reference's clock, s (default the reference's start).
        config: rates and limits (:class:`RolloutConfig`; default its defaults).
        expert: optional labeller, run at ``expert.rate_hz`` on the state actually visited;
            its commands are recorded (``label_fresh`` marks the rows where it was computed,
            ``solve_ok`` whether it succeeded). Pass the same object as ``policy`` for an
            expert flight (it is asked once per tick).
        mixer: chooses the executed command from the policy's and the expert's.
        on_frame: called with (t, image) for every rendered frame.
        front_end: run on every rendered frame (default: ``policy.front_end`` if the policy
            has one); its outputs reach the policy in ``Observation.front_end`` and are
            recorded per frame in ``Episode.front_end``.
        rng: the episode's generator, handed to ``front_end.reset`` (default: seed 0).
    """
    cfg = config or RolloutConfig()
    t0, duration, n_total, schedule, front_end, use_camera = _start(world, policy, reference, expert, initial_state,
                                                                    t0, cfg, front_end, rng)
    hz = world.cfg.physics_hz
    estimator = _start_estimator(cfg, world, rng, reference, t0)
    onboard = isinstance(estimator, _Onboard)
    recorder, held = _Recorder(reference, estimator, cfg.keep_frames), _Held()
    finish: tuple[float, dict] | None = None  # (time, events) when the lap was completed
    step, info = 0, world.info()
    wall = dict.fromkeys(WALL_PARTS, 0.0)
    while step <= n_total:
        t, state = world.t, None
        if schedule.due("camera", step):
            state = _capture_frame(world, t, held, front_end, recorder, on_frame, wall)
            if onboard:
                estimator.observe_frame(held.front_end)
            schedule.done("camera")
        act_policy, act_expert = schedule.due("policy", step), schedule.due("expert", step)
        if act_policy or act_expert:
            state = state or world.state()
            seen = estimator.state() if estimator is not None else _truth_for_policy(state)
            next_gate = estimator.next_gate if onboard else _true_next_gate(world)
            _act(t, step, seen, reference, held, policy, expert, mixer, act_policy, act_expert,
                 min(next_gate, world.track.n_gates - 1), wall, onboard)
            for name, acted in (("policy", act_policy), ("expert", act_expert)):
                if acted:
                    schedule.done(name)
        if schedule.due("record", step):
            recorder.row(t, step, state or world.state(), held)
            schedule.done("record")
        if step == n_total:
            break
        target = schedule.next_step()
        t_wall = time.perf_counter()
        info = _advance(world, cfg, held.cmd, target - step, t0 + target / hz, reference, estimator)
        wall["physics"] += time.perf_counter() - t_wall
        if finish is None and info.lap_complete and info.collision is None:
            finish = (world.t, info.as_dict())
        held_on = (finish is not None and world.t < finish[0] + cfg.finish_hold_s - 1e-9
                   and not _nearing_the_arena_edge(world))
        if info.collision is not None or (cfg.stop_on_done and info.done and not held_on):
            recorder.row(world.t, -2, world.state(), held)  # where the flight ended (between ticks: no fresh label)
            break
        step = int(round((world.t - t0) * hz))  # a completed lap stops world.step early: carry on from there
    meta = {"physics_hz": hz, "record_hz": cfg.record_hz, "camera_hz": cfg.camera_hz if use_camera else None,
            "t0": t0, "duration": duration, "track": world.track.name,
            "front_end": front_end.name if front_end is not None else None, "state_source": cfg.state_source}
    ep = recorder.episode(_final_events(info, finish, policy, expert), expert is not None, meta)
    ep.wall_s = wall
    return ep
