"""The controller flights of DAgger and of the evaluation, as worker functions.

Every flight goes through :func:`bulletrace.flights.rollout.rollout`; this module only decides who
acts when, and with which start:

- **The start.** A flight begins ``lead_s`` seconds before its reference lap's start, on the
  reference's straight-line continuation (the laps' flying start passes gate 0 about 0.3 s
  after the lap starts, so the network, which takes over at the lap's start, flies all ten
  gates itself), optionally perturbed in position and velocity.
- **DAgger** (:class:`DaggerMixer`): the expert during the lead; then the network's command
  when it is within the round's threshold of the expert's on every axis, else the expert's;
  with probability ``noise_p`` per tick the expert's command plus uniform noise.
- **Evaluation** (:class:`HandOver`): the expert flies the lead while the network already
  sees every tick (its history fills with real steps); from the lap's start the network
  alone flies.

Workers keep one world, one expert and one controller per process between flights
(:class:`bulletrace.flights.workers.WorkerCache`) and return each episode to the driver, which writes it.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from bulletrace.control.mpc import MPCConfig
from bulletrace.control.teachers import LineTeacher
from bulletrace.flights.laps import perturbed_start
from bulletrace.flights.rollout import RolloutConfig, rollout
from bulletrace.flights.workers import episode_result, worker_cache
from bulletrace.sim.camera import CameraConfig
from bulletrace.sim.world import QuadState, WorldConfig
from bulletrace.trajectory import reference_state
from bulletrace.types import DaggerRow, FlightResult, FlightRow, Observation


@dataclass
class FlightSpec:
    """One flight: its episode name, reference lap, split and seed (every draw comes from it)."""

    name: str
    lap: str
    split: str
    seed: int
    repetition: int = 0
    track: str | None = None  # a DAgger flight on one of DaggerConfig.extra_tracks (None: the config's track)


class DaggerMixer:
    """DAgger's choice of the executed command (see the module doc).

    Args:
        t_network: time (s, reference clock) from which the network may act.
        threshold: the network acts when |Δc| and every |Δω| to the expert are below it.
        noise_p: probability per tick of executing the expert's command plus noise.
        noise_scale: (4,) half-widths of the uniform noise on (c, ωx, ωy, ωz).
        rng: the flight's generator. ``u_min``/``u_max``: command limits (the noisy command is clipped).
        takeover_m: 0 (the paper's rule alone), or a position error (m, to the reference at the
            tick's time) above which the expert takes over until the error is back below
            ``release_m``. With a wide ``threshold`` this lets the network fly on its own and
            drift, so its data hold the offsets it will meet alone, yet never far enough to crash.
        error_fn: the takeover's error (m) for (t, observation); default |p − p_ref(t)|. The
            ``line`` teacher measures it to the point it tracks (``LineTeacher.tracking_error``).
    """

    def __init__(self, t_network: float, threshold: float, noise_p: float, noise_scale: np.ndarray,
                 rng: np.random.Generator, u_min: np.ndarray, u_max: np.ndarray,
                 takeover_m: float = 0.0, release_m: float = 0.0,
                 error_fn: Callable[[float, Observation], float] | None = None):
        self.t_network, self.threshold, self.noise_p = float(t_network), float(threshold), float(noise_p)
        self.noise_scale = np.asarray(noise_scale, dtype=float)
        self.rng, self.u_min, self.u_max = rng, np.asarray(u_min, float), np.asarray(u_max, float)
        self.takeover_m, self.release_m = float(takeover_m), float(release_m)
        self.error_fn = error_fn
        self.noisy_ticks = 0
        self.takeovers = 0
        self._taken_over = False

    def _position_error(self, t: float, obs: Observation | None) -> float:
        if self.error_fn is not None and obs is not None:
            return float(self.error_fn(t, obs))
        if obs is None or obs.reference is None:
            raise ValueError("a position takeover needs the tick's observation with its reference")
        return float(np.linalg.norm(np.asarray(obs.state[:3]) - reference_state(obs.reference, t)[:3]))

    def __call__(self, t: float, policy_cmd: np.ndarray, expert_cmd: np.ndarray | None,
                 obs: Observation | None = None) -> tuple[np.ndarray, bool]:
        """The command to execute at ``t`` (s) and whether it is the expert's (threshold, takeover, noise)."""
        if expert_cmd is None:
            return policy_cmd, False
        if t < self.t_network - 1e-9:
            return expert_cmd, True
        if self.takeover_m > 0:
            err = self._position_error(t, obs)
            if not self._taken_over and err > self.takeover_m:
                self._taken_over = True
                self.takeovers += 1
            elif self._taken_over and err < self.release_m:
                self._taken_over = False
        if self.noise_p > 0 and self.rng.random() < self.noise_p:
            self.noisy_ticks += 1
            noisy = expert_cmd + self.rng.uniform(-self.noise_scale, self.noise_scale)
            return np.clip(noisy, self.u_min, self.u_max), True
        if not self._taken_over and np.all(np.abs(policy_cmd - expert_cmd) < self.threshold):
            return policy_cmd, False
        return expert_cmd, True


class HandOver:
    """Expert before ``t_switch``, the controller after; the controller sees every tick."""

    def __init__(self, expert: Any, controller: Any, t_switch: float):
        self.expert, self.controller, self.t_switch = expert, controller, float(t_switch)
        self.rate_hz = controller.rate_hz
        self.front_end = getattr(controller, "front_end", None)

    def reset(self) -> None:
        """Start a flight: both policies reset."""
        self.expert.reset()
        self.controller.reset()

    def act(self, obs: Observation) -> np.ndarray:
        """The expert's command before the switch time, the controller's after."""
        cmd = self.controller.act(obs)
        return self.expert.act(obs) if obs.t < self.t_switch - 1e-9 else cmd


def flight_start(reference: Any, lead_s: float, perturb_pos: float, perturb_vel: float,
                 rng: np.random.Generator, arena: Any = None) -> tuple[float, QuadState]:
    """(start time, start state): ``lead_s`` before the lap's start on the reference, perturbed
    uniformly by ±``perturb_pos`` m and ±``perturb_vel`` m/s on each axis.

    With ``arena`` (the track's ``ArenaSpec``), a start outside it is a ValueError that says why
    (the lead-in runs back along gate 0's approach, ``3 m + lead_s × entry speed``) instead of a
    flight that ends at once with ``collision: arena``.
    """
    t_start = float(reference.t0) - lead_s
    x0 = perturbed_start(reference, rng, perturb_pos, perturb_vel, t_start)
    if arena is not None:
        p = np.asarray(x0.p, dtype=float)
        if not arena.contains(p):
            raise ValueError(f"the flight's start {lead_s:g} s before the lap (at {np.round(p, 2).tolist()} m) is "
                             f"outside the arena x {list(arena.x)}, y {list(arena.y)}, z {list(arena.z)}: move gate 0 "
                             "further inside along its approach")
    return t_start, x0


def flight_row(ep, spec: FlightSpec, t_network: float) -> FlightRow:
    """The summary of one controller flight; gates count from ``t_network`` (out of all the track's)."""
    gate_times = np.asarray(ep.events.get("gate_times", []), dtype=float)
    after = ep.t >= t_network - 1e-9
    err = ep.position_error()[after]
    return {"episode": spec.name, "lap": spec.lap, "split": spec.split, "repetition": spec.repetition,
            "seed": spec.seed, "gates": int(np.sum(gate_times >= t_network - 1e-9)),
            "gates_before_network": int(np.sum(gate_times < t_network - 1e-9)),
            "success": bool(ep.success), "collision": ep.events.get("collision"),
            "lap_time": ep.events.get("lap_time"), "t_network": t_network,
            "mean_err_m": float(np.nanmean(err)) if len(err) else None,
            "max_err_m": float(np.nanmax(err)) if len(err) else None,
            "network_share": float(np.mean(~ep.expert_acting[after])) if after.any() else 0.0,
            "flight_s": float(ep.t[-1] - ep.t[0])}


def fly_dagger(task: dict[str, Any], shared: dict[str, Any]) -> FlightResult:
    """Worker: one DAgger flight with the round's checkpoint (``shared``: :func:`flight_assets`)."""
    cfg, spec, r = task["config"], task["spec"], task["round"]
    c = worker_cache()
    if spec.track is not None:  # a flight on another track: its own track and laps
        shared = {**shared["extra"][spec.track], "checkpoint": shared["checkpoint"]}
    looks = cfg.branch != "none" or cfg.gate_net is not None  # GateNet looks through the camera
    world = c.world(shared["track"], _world_config(cfg.width, cfg.height, camera=looks))
    ctrl = c.controller(shared["checkpoint"], c.K(world))
    ctrl.use_track(world.track)
    mpc = c.expert(MPCConfig(rate_hz=ctrl.rate_hz, sqp_iterations=cfg.label_iterations))
    reference = shared["laps"][spec.lap]
    expert: Any = mpc
    error_fn = None
    if cfg.teacher == "line":
        expert = LineTeacher(mpc, shared["lines"][spec.lap])
        error_fn = lambda t, obs: expert.tracking_error(obs)  # noqa: E731
    rng = np.random.default_rng(spec.seed)
    t_start, x0 = flight_start(reference, cfg.expert_lead_s, cfg.perturb_pos, cfg.perturb_vel, rng,
                               world.track.arena)
    mixer = DaggerMixer(reference.t0, cfg.round_threshold(r), cfg.round_noise_p(r),
                        np.array([cfg.noise_c] + [cfg.noise_omega] * 3), rng,
                        mpc.config.u_min, mpc.config.u_max, cfg.takeover_m, cfg.release_m, error_fn)
    rc = RolloutConfig(record_hz=ctrl.rate_hz, camera_hz=cfg.camera_hz, keep_frames=False,
                       duration=cfg.expert_lead_s + cfg.flight_s if cfg.flight_s > 0 else None,
                       state_source=cfg.state_source)
    ep = rollout(world, ctrl, reference, expert=expert, initial_state=x0, t0=t_start, config=rc, mixer=mixer, rng=rng)
    ep.meta.update({"lap": spec.lap, "split": spec.split, "round": r, "seed": spec.seed, "kind": "dagger",
                    "t_network": float(reference.t0), "noisy_ticks": mixer.noisy_ticks,
                    "takeovers": mixer.takeovers})
    base = flight_row(ep, spec, float(reference.t0))
    err = base["mean_err_m"] or 0
    if isinstance(expert, LineTeacher):  # the line teacher's flights are judged by the error to its line
        ep.meta["teacher"] = "line"
        err = float(np.mean(expert.errors)) if expert.errors else 0.0
    row: DaggerRow = {**base, "round": r, "used": bool(base["collision"] is None and err <= cfg.drop_error_m),
                      "labels": int(np.sum(ep.label_fresh & ep.solve_ok)), "takeovers": mixer.takeovers,
                      "label_failures": int(np.sum(ep.label_fresh & ~ep.solve_ok)), "wall_s": ep.wall_s}
    if isinstance(expert, LineTeacher):
        row["line_err_m"] = err
    if spec.track is not None:
        row["track"] = spec.track
        ep.meta["track_file"] = spec.track
    return episode_result(spec.name, ep, row)


def _world_config(width: int, height: int, camera: bool) -> WorldConfig:
    """The world of a controller flight; without a camera where nothing looks (the blind branch, the expert)."""
    return WorldConfig(camera=CameraConfig(width=width, height=height) if camera else None)


def fly_eval(task: dict[str, Any], shared: dict[str, Any]) -> FlightResult:
    """Worker: one evaluation flight of the controller in ``shared["checkpoint"]``, or of the
    MPC expert when that is None.

    Keeps the frames (and the image and attention front-end outputs) only when
    ``task['keep_frames']``; returns the episode and its row for the driver to write.
    """
    cfg, spec = task["config"], task["spec"]
    c = worker_cache()
    blob, user = shared["checkpoint"], shared.get("policy")
    own = c.user_policy(user) if user else None  # a researcher's own controller (flights.user_policy)
    video = bool(task.get("keep_frames"))
    looks = video or (blob is not None and c.looks(blob)) or (own is not None and own.front_end is not None)
    world = c.world(shared["track"], _world_config(cfg.width, cfg.height, camera=looks))
    reference = shared["laps"][spec.lap]
    rng = np.random.default_rng(spec.seed)
    t_start, x0 = flight_start(reference, cfg.lead_s, cfg.perturb_pos, cfg.perturb_vel, rng, world.track.arena)
    # A video flight flies on for 1 s after the finish (its events stay those at the finish).
    rc = RolloutConfig(record_hz=25.0, camera_hz=cfg.camera_hz, keep_frames=video, extra_time=cfg.extra_time,
                       finish_hold_s=min(1.0, cfg.extra_time) if video else 0.0, state_source=cfg.state_source)
    if blob is None and own is None:
        policy = c.expert(MPCConfig())
        ep = rollout(world, policy, reference, expert=policy, initial_state=x0, t0=t_start, config=rc, rng=rng)
    else:
        ctrl = c.controller(blob, c.K(world)) if own is None else own
        ctrl.use_track(world.track)
        policy = HandOver(c.expert(MPCConfig(rate_hz=ctrl.rate_hz, sqp_iterations=1)), ctrl, reference.t0)
        ep = rollout(world, policy, reference, initial_state=x0, t0=t_start, config=rc, rng=rng)
    if not video:  # the bulky outputs only travel with a video's frames
        ep.front_end = {k: v for k, v in ep.front_end.items() if k not in ("image", "attention")}
    ep.meta.update({"lap": spec.lap, "split": spec.split, "seed": spec.seed, "kind": "evaluation",
                    "checkpoint": task["checkpoint"], "t_network": float(reference.t0)})
    return episode_result(spec.name, ep, flight_row(ep, spec, float(reference.t0)))


def _expert_always(t: float, policy_cmd: np.ndarray, expert_cmd: np.ndarray | None, obs: Observation
                   ) -> tuple[np.ndarray, bool]:
    """The mixer of an offline comparison: the expert's command is always executed."""
    if expert_cmd is None:
        raise ValueError("an offline comparison needs the expert")
    return expert_cmd, True


def fly_offline(task: dict[str, Any], shared: dict[str, Any]) -> dict[str, Any]:
    """Worker: the MPC flies a lap while the controller computes its command at every tick
    (it never acts); returns per-command squared and absolute errors against the MPC.
    """
    cfg, spec = task["config"], task["spec"]
    c = worker_cache()
    blob = shared["checkpoint"]
    world = c.world(shared["track"], _world_config(cfg.width, cfg.height, camera=c.looks(blob)))
    reference = shared["laps"][spec.lap]
    ctrl = c.controller(blob, c.K(world))
    ctrl.use_track(world.track)
    expert = c.expert(MPCConfig(rate_hz=ctrl.rate_hz, sqp_iterations=1))
    rng = np.random.default_rng(spec.seed)
    t_start, x0 = flight_start(reference, cfg.lead_s, 0.0, 0.0, rng, world.track.arena)
    rc = RolloutConfig(record_hz=ctrl.rate_hz, camera_hz=cfg.camera_hz, keep_frames=False,
                       state_source=cfg.state_source)
    ep = rollout(world, ctrl, reference, expert=expert, initial_state=x0, t0=t_start, config=rc,
                 mixer=_expert_always, rng=rng)
    rows = ep.label_fresh & ep.solve_ok & (ep.t >= reference.t0 - 1e-9)
    d = ep.policy_command[rows] - ep.expert_command[rows]
    return {"episode": spec.name, "lap": spec.lap, "split": spec.split, "n": int(rows.sum()),
            "sq": (d ** 2).sum(axis=0).tolist(), "abs": np.abs(d).sum(axis=0).tolist(), "pid": os.getpid()}
