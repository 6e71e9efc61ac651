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
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from bulletrace.limits import STATE_SOURCES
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
    # step, bulletrace.sim.estimation.OnboardEstimator; ``sensors`` None: the defaults). The
    # episode records both (``state`` true, ``estimate`` estimated).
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
        if self.state_source == "estimate" and self.kinematic:
            raise ValueError("rollout: a kinematic replay has no sensors: state_source must be ground_truth")
        if not 0 <= self.finish_hold_s <= 10:
            raise ValueError(f"rollout: finish_hold_s = {self.finish_hold_s!r}: expected a time in [0, 10] s")


def _ticks(rate: float | None, physics_hz: float, n_steps: int) -> list[int]:
    if not rate:
        return []
    period = physics_hz / rate
    # Nearest physics step, halves rounded up (Python's round() goes to even and could repeat ticks).
    return [int(math.floor(k * period + 0.5)) for k in range(int(math.floor(n_steps / period + 1e-9)) + 1)]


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
    use_camera = world.camera is not None and cfg.camera_hz
    if front_end is None:
        front_end = getattr(policy, "front_end", None)
    if front_end is not None and not use_camera:
        raise ValueError(f"front end '{front_end.name}' needs the camera: give the world a CameraConfig "
                         "and the rollout a camera_hz")
    schedule = {
        "camera": _ticks(cfg.camera_hz if use_camera else None, hz, n_total),
        "policy": _ticks(policy.rate_hz, hz, n_total),
        "expert": _ticks(expert.rate_hz, hz, n_total) if expert is not None else [],  # same as policy's if same
        "record": _ticks(cfg.record_hz, hz, n_total),
    }
    nxt = {k: 0 for k in schedule}
    policy.reset()
    if expert is not None and expert is not policy:
        expert.reset()
    if front_end is not None:
        front_end.reset(rng if rng is not None else np.random.default_rng(0))
    estimator = None
    if cfg.state_source == "estimate":
        from bulletrace.sim.estimation import OnboardEstimator

        estimator = OnboardEstimator(cfg.sensors)
        sensor_rng = np.random.default_rng((rng if rng is not None else np.random.default_rng(0)).integers(2**63))
        estimator.reset(world.t, world.state().as_array(), sensor_rng)

    rec: dict[str, list] = {k: [] for k in ("t", "state", "reference", "command", "expert_command",
                                            "policy_command", "expert_acting", "label_fresh", "solve_ok",
                                            "estimate")}
    frames, frame_t, fe_out = [], [], []
    image, image_t, new_image, fe = None, None, False, None
    nan4 = np.full(4, np.nan)
    cmd = np.array([9.81, 0.0, 0.0, 0.0])
    pol_cmd, exp_cmd, expert_acting = cmd.copy(), nan4.copy(), False
    exp_ok, fresh_step = False, -1
    step, info = 0, world.info()

    def record(t, step, state, cmd, pol_cmd, exp_cmd, expert_acting):
        rec["t"].append(t)
        rec["state"].append(state.as_array())
        rec["reference"].append(reference_state(reference, t) if reference is not None else np.full(13, np.nan))
        rec["command"].append(np.array(cmd, dtype=float))
        rec["expert_command"].append(exp_cmd.copy())
        rec["policy_command"].append(pol_cmd.copy())
        rec["expert_acting"].append(bool(expert_acting))
        rec["label_fresh"].append(fresh_step == step)
        rec["solve_ok"].append(bool(exp_ok))
        if estimator is not None:
            rec["estimate"].append(estimator.state())

    def due(name: str, step: int) -> bool:
        ticks = schedule[name]
        return nxt[name] < len(ticks) and ticks[nxt[name]] == step

    finish: tuple[float, dict] | None = None  # (time, events) when the lap was completed
    while step <= n_total:
        t = world.t
        state = None
        if due("camera", step):
            state = world.state()
            image, image_t, new_image = world.camera.render(state.p, state.q), t, True
            image.flags.writeable = False  # shared by the policy and the episode: nobody edits it
            frame_t.append(t)
            if cfg.keep_frames:
                frames.append(image)
            if front_end is not None:
                fe = {k: np.asarray(v) for k, v in front_end(image, t).items()}
                for v in fe.values():
                    v.flags.writeable = False
                fe_out.append(fe)
            if on_frame is not None:
                on_frame(t, image)
            nxt["camera"] += 1
        act_policy, act_expert = due("policy", step), due("expert", step)
        if act_policy or act_expert:
            state = state or world.state()
            seen = estimator.state() if estimator is not None else state.as_array()
            obs = Observation(t, seen, reference, image, image_t, new_image, fe, cmd.copy())
            if act_policy:
                pol_cmd = np.asarray(policy.act(obs), dtype=float)
                new_image = False
                nxt["policy"] += 1
            if act_expert:
                # The expert flying itself (expert is policy) is asked once per tick.
                exp_cmd = pol_cmd.copy() if expert is policy else np.asarray(expert.act(obs), dtype=float)
                exp_ok = bool(getattr(expert, "last_success", True))
                fresh_step = step
                nxt["expert"] += 1
            if mixer is not None:
                cmd, expert_acting = mixer(t, pol_cmd, exp_cmd if expert is not None else None, obs)
                cmd = np.asarray(cmd, dtype=float)
            else:
                cmd, expert_acting = pol_cmd, policy is expert
        if due("record", step):
            record(t, step, state or world.state(), cmd, pol_cmd, exp_cmd, expert_acting)
            nxt["record"] += 1
        if step == n_total:
            break
        upcoming = [schedule[k][nxt[k]] for k in schedule if nxt[k] < len(schedule[k])]
        target = min([n_total] + upcoming)
        if cfg.kinematic:
            t_next = t0 + target / hz
            info = world.teleport(QuadState.from_array(reference_state(reference, t_next)), t_next)
        elif estimator is None:
            info = world.step(cmd, target - step)
        else:  # one physics step at a time: the sensors sample every one
            for _ in range(target - step):
                info = world.step(cmd, 1)
                estimator.observe(world.t, world.state().as_array())
                if info.collision is not None or info.lap_complete:
                    break
        if finish is None and info.lap_complete and info.collision is None:
            finish = (world.t, info.as_dict())
        held = finish is not None and world.t < finish[0] + cfg.finish_hold_s - 1e-9
        if info.collision is not None or (cfg.stop_on_done and info.done and not held):
            # Where the flight ended (between ticks: no fresh label).
            record(world.t, -2, world.state(), cmd, pol_cmd, exp_cmd, expert_acting)
            break
        # A completed lap stops world.step early: carry on from where it stopped.
        step = int(round((world.t - t0) * hz))
    events = info.as_dict()
    if finish is not None and events.get("collision") is not None:  # a crash while holding after the finish
        events = {**finish[1], "collision_after_finish": events["collision"]}
    events.pop("new_gates", None)
    for who, p in (("policy", policy), ("expert", expert)):
        failures = getattr(p, "failures", None)
        if failures is not None:
            events[f"{who}_failures"] = int(failures)
    arr = {k: np.array(v) for k, v in rec.items()}
    front = {k: np.stack([o[k] for o in fe_out]) for k in fe_out[0]} if fe_out else {}
    return Episode(
        t=arr["t"], state=arr["state"].reshape(-1, 13), reference=arr["reference"].reshape(-1, 13),
        command=arr["command"].reshape(-1, 4), expert_command=arr["expert_command"].reshape(-1, 4),
        policy_command=arr["policy_command"].reshape(-1, 4), expert_acting=arr["expert_acting"].astype(bool),
        label_fresh=arr["label_fresh"].astype(bool), solve_ok=arr["solve_ok"].astype(bool) & (expert is not None),
        frame_t=np.array(frame_t), frames=np.stack(frames) if frames else None, events=events,
        front_end=front, estimate=arr["estimate"].reshape(-1, 13) if estimator is not None else None,
        meta={"physics_hz": hz, "record_hz": cfg.record_hz, "camera_hz": cfg.camera_hz if use_camera else None,
              "t0": t0, "duration": duration, "track": world.track.name,
              "front_end": front_end.name if front_end is not None else None, "state_source": cfg.state_source})
