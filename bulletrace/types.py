"""The types every flight shares: what a policy sees, what it is, what a flight records.

The rollout loop (:mod:`bulletrace.flights.rollout`), the controllers (:mod:`bulletrace.control`),
the MPC expert, the front ends (:mod:`bulletrace.vision.frontend`) and the episode files
(:mod:`bulletrace.dataset`) import these, and nothing else from each other, to talk.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NotRequired, Protocol, TypedDict

import numpy as np

#: The paper's four visual branches (front end + controller), in the order of its tables: the one list.
BRANCHES: tuple[str, ...] = ("attention", "tracks", "image", "none")


class Reference(Protocol):
    """A reference lap: ``sample(times)`` returns an object with arrays ``t, p, q, v, a,
    omega, thrust`` (world frame, q = (w, x, y, z), ω body rad/s, thrust m/s²) and the
    attributes ``t0`` and ``t_end`` (s). It is immutable: the same object returns the same samples
    for the same times (the MPC expert samples ahead and keeps the table). See
    :mod:`bulletrace.trajectory`.
    """

    t0: float
    t_end: float

    def sample(self, t: Any) -> Any:
        """The reference's flat outputs (position and derivatives, yaw) at times ``t`` (s)."""


@dataclass
class Observation:
    """What a policy sees at a control tick.

    ``state`` is (13,) = p (world m), q (w, x, y, z), v (world m/s), ω (body rad/s);
    ``image`` is the latest FPV frame (or None) rendered at ``image_t``; ``new_image``
    says whether it arrived since the previous tick. ``front_end`` holds the outputs
    of the flight's front end (see :class:`FrontEnd`) for that frame. ``executed`` is
    the command executed since the previous tick (the mixer may have picked the
    expert's), (4,) = (c m/s², ωx, ωy, ωz rad/s). ``next_gate``: the race's next gate (only
    the privileged ladder rungs read it, :mod:`bulletrace.control.privileged`). ``onboard``: the
    state and the next gate are the drone's own estimate (``state_source: onboard``); nothing may
    then be simulated from them in place of a measurement.
    """

    t: float
    state: np.ndarray
    reference: Any = None
    image: np.ndarray | None = None
    image_t: float | None = None
    new_image: bool = False
    front_end: dict[str, np.ndarray] | None = None
    executed: np.ndarray | None = None
    next_gate: int | None = None
    onboard: bool = False


class Policy(Protocol):
    """Anything that maps an :class:`Observation` to a command (c m/s², ωx, ωy, ωz rad/s).

    Optional attributes the loop reads: ``front_end`` (a :class:`FrontEnd` the loop runs
    on every frame when the caller passes none), ``last_success`` (False when the latest
    command is a fallback, e.g. a failed MPC solve) and ``failures`` (a count).
    """

    @property
    def rate_hz(self) -> float:
        """Hz: how often the rollout asks for a command."""

    def reset(self) -> None:
        """Start a flight."""

    def act(self, obs: Observation) -> np.ndarray:
        """The command (4,): collective thrust m/s², body rates ωx, ωy, ωz rad/s."""


class FrontEnd(Protocol):
    """A visual front end run by the rollout on every rendered frame.

    ``reset(rng)`` starts a flight (the generator is the episode's); ``__call__(image, t)``
    returns a dict of fixed-shape arrays for that frame (e.g. ``tracks`` (40, 5)). The
    loop hands the dict to the policy (``Observation.front_end``) and records it per
    frame (``Episode.front_end``), so a live controller, training data and overlays see
    the same numbers.
    """

    name: str

    def reset(self, rng: np.random.Generator) -> None:
        """Start a flight (``rng``: the episode's generator)."""

    def __call__(self, image: np.ndarray, t: float) -> dict[str, np.ndarray]:
        """The fixed-shape outputs for the frame ``image`` (H, W, 3 uint8) taken at ``t`` (s)."""


Mixer = Callable[[float, np.ndarray, "np.ndarray | None", "Observation"], "tuple[np.ndarray, bool]"]
"""(t, policy_command, expert_command, observation) -> (command to execute, expert_acting).

The observation is the tick's (its state and reference let a mixer hand over on the
position error, see :class:`bulletrace.flights.policy_flights.DaggerMixer`)."""


@dataclass
class Episode:
    """One flight. Per-record arrays share the leading axis; frames have their own clock.

    Arrays: ``t`` (N,) s; ``state`` (N, 13); ``reference`` (N, 13) reference state
    (p, q, v, ω; NaN without a reference); ``command`` (N, 4) executed command;
    ``expert_command`` (N, 4) the expert's latest command (NaN without an expert);
    ``policy_command`` (N, 4) the acting policy's latest command; ``expert_acting`` (N,)
    whether the expert's command was executed; ``label_fresh`` (N,) whether the expert
    computed ``expert_command`` for this row's state (False where it is held from an
    earlier tick or there is no expert); ``solve_ok`` (N,) whether that expert command
    came from a successful solve (False for a fallback or without an expert).
    ``frame_t`` (F,) camera times (recorded even when frames are not kept); ``frames``
    (F, H, W, 3) uint8 or None; ``front_end`` name -> (F, ...) per-frame front-end
    outputs. ``events``: gate times, collision, lap time, solver failures. ``estimate``
    (N, 13): the drone's own state estimate at each row when the policy flew on it
    (``state_source: estimate``; ``state`` stays the true state), else None. ``wall_s``: the
    seconds this run of the flight spent per part (rendering, front end, policy, expert,
    physics; :data:`bulletrace.flights.rollout.WALL_PARTS`): a measurement of the machine, not
    of the flight, so it is not stored with the episode.
    """

    t: np.ndarray
    state: np.ndarray
    reference: np.ndarray
    command: np.ndarray
    expert_command: np.ndarray
    policy_command: np.ndarray
    expert_acting: np.ndarray
    frame_t: np.ndarray
    frames: np.ndarray | None
    events: dict[str, Any]
    meta: dict[str, Any] = field(default_factory=dict)
    label_fresh: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))  # all False when not given
    solve_ok: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    front_end: dict[str, np.ndarray] = field(default_factory=dict)
    estimate: np.ndarray | None = None
    wall_s: dict[str, float] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        n = len(self.t)
        if self.label_fresh is None or (n and len(self.label_fresh) == 0):
            self.label_fresh = np.zeros(n, dtype=bool)
        if self.solve_ok is None or (n and len(self.solve_ok) == 0):
            self.solve_ok = np.zeros(n, dtype=bool)

    @property
    def gates_passed(self) -> int:
        """Gates passed in order during the flight."""
        return len(self.events.get("gate_times", []))

    @property
    def success(self) -> bool:
        """Whether the lap was completed without a collision."""
        return bool(self.events.get("lap_complete")) and self.events.get("collision") is None

    def position_error(self) -> np.ndarray:
        """|p − p_ref| (N,) in m (NaN where there is no reference)."""
        return np.linalg.norm(self.state[:, :3] - self.reference[:, :3], axis=1)

    def frame_index(self, t: np.ndarray) -> np.ndarray:
        """Index of the latest frame rendered at or before each time in ``t`` (−1: none yet)."""
        return np.searchsorted(self.frame_t, np.asarray(t) + 1e-9, side="right") - 1


class FlightRow(TypedDict):
    """One controller flight's summary (a row of ``results.json``'s ``flights`` and of the episode
    index): names, the seed, gates counted from the network's take-over at ``t_network`` (s),
    ``collision`` (what it hit, None), ``lap_time`` (s, None unless completed), the position error
    to the reference after the take-over (m), the share of those ticks the network flew, the
    flight's length (s); ``track``: the track file of a DAgger flight on another track.
    """

    episode: str
    lap: str
    split: str
    repetition: int
    seed: int
    gates: int
    gates_before_network: int
    success: bool
    collision: str | None
    lap_time: float | None
    t_network: float
    mean_err_m: float | None
    max_err_m: float | None
    network_share: float
    flight_s: float
    track: NotRequired[str]


class DaggerRow(FlightRow):
    """A DAgger flight's row: its ``round``, whether its ticks are ``used`` for training (no collision,
    error within the run's ``drop_error_m``), the fresh successful ``labels``, the expert's
    ``takeovers``, the failed label solves; ``line_err_m``: the mean error to the line teacher's line (m);
    ``wall_s``: the flight's seconds per part (:attr:`Episode.wall_s`).
    """

    round: int
    used: bool
    labels: int
    takeovers: int
    label_failures: int
    line_err_m: NotRequired[float]
    wall_s: NotRequired[dict[str, float]]


class FlightResult(TypedDict):
    """What a worker returns for one flight; the driver writes it (``flights.workers.write_result``)."""

    name: str
    episode: Episode
    row: dict[str, Any]
    extras: dict[str, Any] | None


#: What a command is: collective thrust (m/s², along the body z axis) and body rates (rad/s, body frame).
COMMAND_EXPECTED = "4 finite numbers (c m/s², ωx, ωy, ωz rad/s)"


def checked_command(command: Any, what: str = "command", note: str = "") -> np.ndarray:
    """``command`` as a (4,) float array; ValueError naming ``what`` and the entry otherwise (e.g.
    ``command[2]: expected a finite number, got nan``); ``note`` is added to a non-finite entry's message.
    """
    try:
        cmd = np.asarray(command, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected {COMMAND_EXPECTED}, got {command!r}") from None
    if cmd.shape != (4,):
        raise ValueError(f"{what}: expected {COMMAND_EXPECTED}, got shape {cmd.shape}")
    if not np.isfinite(cmd).all():
        i = int(np.flatnonzero(~np.isfinite(cmd))[0])
        raise ValueError(f"{what}[{i}]: expected a finite number{note}, got {cmd[i]}")
    return cmd
