"""Privileged gate inputs for the state branch: the ladder that says what perception must deliver.

Not the paper's controllers (ours). A rung replaces a camera's front end by what a
perfect — or realistically imperfect — detector of the *next gate* would report, computed from
the simulator, so a state-only network trained on it says whether that information suffices to
imitate a teacher. "Next gate" is the race's progress (:func:`bulletrace.sim.race.next_gate_at`
on a recorded flight, ``World.race.next_gate`` live: the same count).

Kinds (values appended to the 30 state features, per network step):

- ``gate``: the next gate's centre in the body frame (3, m);
- ``gate10`` / ``gate30``: that centre as a detector measures it: its range with Gaussian
  noise of 10 % / 30 % (RMS, relative) and its direction 2° / 5° off (RMS angle) — a gate of
  known size seen at distance gives the bearing far better than the range;
- ``bearing`` / ``bearing3``: the unit vector to it in the body frame (3), exact / with 3° of
  noise (RMS angle);
- ``loc10`` / ``loc30``: p̂ − p_ref (3, world m) where p̂ = g − R ĉ is the position the known
  map gives from the noisy centre ĉ (``gate10`` / ``gate30``), the gate's world centre g and
  the attitude R: localisation against the track map, the oracle's input made from a gate
  measurement instead of the true position;
- ``loc10v``: as ``loc10``, but measured only while the next gate's centre is in the camera
  image (the default FPV camera); otherwise p̂ is carried on by the velocity the state branch
  sees (p̂ += v dt), from the flight's start point when no gate was seen yet: what a detector
  that sees only the image could deliver, with the simplest filter;
- ``gatemap10``: the next gate's centre in the body frame, R^T (g − p̂), where p̂ is a Kalman
  filter's position against the known map (:class:`bulletrace.estimation.map_localiser.MapLocaliser`)
  fed with ``gate10``-sized measurements while the gate is in view (and where the filter expects
  it), carried by the velocity between, from the reference lap's start point: the next gate
  always, from what a camera and the state branch observe — no position.

Noise is drawn per network step, independently (a detector's error without memory); the
generator is the flight's (:meth:`PrivilegedInput.reset`) or, for training rows, one per episode.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from bulletrace.estimation.map_localiser import MapLocaliser
from bulletrace.geometry import quat_to_rot
from bulletrace.sim.camera_model import default_camera_model
from bulletrace.sim.track import Track

PRIVILEGED: dict[str, int] = {"none": 0, "gate": 3, "gate10": 3, "gate30": 3, "bearing": 3, "bearing3": 3,
                              "loc10": 3, "loc30": 3, "loc10v": 3, "gatemap10": 3}
"""Kind -> values per step (the kinds are described in the module docstring)."""

# kind -> (relative range noise, bearing noise in degrees), both RMS
_NOISE = {"gate10": (0.10, 2.0), "gate30": (0.30, 5.0), "loc10": (0.10, 2.0), "loc30": (0.30, 5.0),
          "loc10v": (0.10, 2.0), "gatemap10": (0.10, 2.0)}
SEQUENTIAL = ("loc10v", "gatemap10")  # kinds that carry a state from tick to tick (their rows are computed in order)


def _tilt(b: np.ndarray, deg: float, rng: np.random.Generator) -> np.ndarray:
    """Unit vectors ``b`` (N, 3) turned by a random small angle of ``deg`` RMS."""
    out = b + rng.normal(size=b.shape) * (np.radians(deg) / np.sqrt(2.0))
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def privileged_dim(kind: str) -> int:
    """Values a rung adds to each step's state features; ValueError for an unknown kind."""
    if kind not in PRIVILEGED:
        raise ValueError(f"privileged input {kind!r}: expected one of {', '.join(PRIVILEGED)}")
    return PRIVILEGED[kind]


def gate_centre_body(track: Track, gate: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(N, 3) the centre of gate ``gate[i]`` in the body frame of pose (p[i] world m, q[i] wxyz), m."""
    gate, p, q = np.atleast_1d(gate), np.atleast_2d(p), np.atleast_2d(q)
    centres = np.array([track.spec.gates[int(g)].position for g in gate], dtype=float)
    return np.einsum("nji,nj->ni", quat_to_rot(q), centres - p)


def privileged_features(kind: str, track: Track, gate: np.ndarray, state: np.ndarray, reference: np.ndarray,
                        rng: np.random.Generator, t: np.ndarray | None = None,
                        carry: dict[str, Any] | None = None) -> np.ndarray:
    """(N, privileged_dim(kind)) float32 for states (N, 13) whose next gate is ``gate`` (N,),
    with the reference states (N, 13) at the same clock times; noise from ``rng``. A
    :data:`SEQUENTIAL` kind needs the rows' times ``t`` (N,) s, in order, and ``carry`` (a dict
    kept between calls of one flight; empty at its start).
    """
    state, reference = np.atleast_2d(np.asarray(state, float)), np.atleast_2d(np.asarray(reference, float))
    if privileged_dim(kind) == 0:
        return np.zeros((len(state), 0), dtype=np.float32)
    centre, visible = simulated_measurement(kind, track, np.atleast_1d(gate), state, rng)
    return features_from_measurement(kind, track, gate, state, reference, centre, visible, t, carry)


def simulated_measurement(kind: str, track: Track, gate: np.ndarray, state: np.ndarray, rng: np.random.Generator
                          ) -> tuple[np.ndarray, np.ndarray]:
    """What a detector of the rung's quality reports for states (N, 13): the next gate's centre
    in the body frame (N, 3) m with the rung's noise, and whether it is in the camera image (N,)
    (computed for :data:`SEQUENTIAL` kinds only; True otherwise).
    """
    c = gate_centre_body(track, gate, state[:, :3], state[:, 3:7])
    dist = np.linalg.norm(c, axis=1, keepdims=True)
    bearing = c / np.maximum(dist, 1e-6)
    if kind in _NOISE:
        frac, deg = _NOISE[kind]
        dist = dist * np.maximum(1.0 + frac * rng.normal(size=dist.shape), 0.05)  # range first, then direction
        c = _tilt(bearing, deg, rng) * dist
    elif kind == "bearing3":
        c = _tilt(bearing, 3.0, rng) * dist
    visible = np.ones(len(c), dtype=bool)
    if kind in SEQUENTIAL:
        cam = default_camera_model()
        for i in range(len(c)):
            centre = np.asarray(track.spec.gates[int(gate[i])].position, dtype=float)[None]
            visible[i] = bool(cam.in_view(centre, state[i, :3], state[i, 3:7])[0])
    return c, visible


def features_from_measurement(kind: str, track: Track, gate: np.ndarray, state: np.ndarray, reference: np.ndarray,
                              centre: np.ndarray, visible: np.ndarray, t: np.ndarray | None = None,
                              carry: dict[str, Any] | None = None) -> np.ndarray:
    """The rung's values from a gate measurement — simulated (:func:`simulated_measurement`) or
    a front end's (:class:`bulletrace.vision.frontend.GateFrontEnd`): ``centre`` (N, 3) body-frame
    m, ``visible`` (N,) whether it was measured (only :data:`SEQUENTIAL` kinds read it).
    """
    state, reference = np.atleast_2d(np.asarray(state, float)), np.atleast_2d(np.asarray(reference, float))
    centre, gate = np.atleast_2d(np.asarray(centre, float)), np.atleast_1d(gate)
    if kind == "gatemap10":
        if t is None or carry is None:
            raise ValueError(f"the privileged input {kind!r} carries a state: pass the rows' times and a carry")
        return _localised(track, gate, state, reference, centre, visible, np.atleast_1d(np.asarray(t, float)), carry)
    if kind.startswith("gate"):
        return centre.astype(np.float32)
    if kind.startswith("bearing"):
        return (centre / np.maximum(np.linalg.norm(centre, axis=1, keepdims=True), 1e-6)).astype(np.float32)
    g = np.array([track.spec.gates[int(i)].position for i in gate], dtype=float)
    p_map = g - np.einsum("nij,nj->ni", quat_to_rot(state[:, 3:7]), centre)  # the map's position of the drone
    if kind not in SEQUENTIAL:
        return (p_map - reference[:, :3]).astype(np.float32)
    if t is None or carry is None:
        raise ValueError(f"the privileged input {kind!r} carries a state: pass the rows' times and a carry")
    t = np.atleast_1d(np.asarray(t, dtype=float))
    out = np.empty((len(state), 3))
    for i in range(len(state)):
        if visible[i]:
            p_hat = p_map[i]
        elif "p_hat" in carry:
            p_hat = carry["p_hat"] + state[i, 7:10] * (t[i] - carry["t"])
        else:  # nothing seen yet: the flight's known start
            p_hat = state[i, :3]
        carry["p_hat"], carry["t"] = p_hat, float(t[i])
        out[i] = p_hat - reference[i, :3]
    return out.astype(np.float32)


def _localised(track: Track, gate: np.ndarray, state: np.ndarray, reference: np.ndarray, centre: np.ndarray,
               visible: np.ndarray, t: np.ndarray, carry: dict[str, Any]) -> np.ndarray:
    """``gatemap10``'s values: each row's next gate from the map-localised position (in order)."""
    cam = default_camera_model()
    out = np.empty((len(state), 3))
    for i in range(len(state)):
        loc = carry.get("localiser")
        if loc is None:  # the flight's first row: the reference lap's start point, not the drone's
            loc = carry["localiser"] = MapLocaliser()
            loc.reset(reference[i, :3], float(t[i]))
        loc.predict(state[i, 7:10], float(t[i]))
        R = quat_to_rot(state[i, 3:7][None])[0]
        g = np.asarray(track.spec.gates[int(gate[i])].position, dtype=float)
        if visible[i] and bool(cam.in_view(g[None], loc.p, state[i, 3:7])[0]):
            loc.update(g, R, centre[i])
        out[i] = R.T @ (g - loc.p)
    return out.astype(np.float32)


def episode_rng(name: str) -> np.random.Generator:
    """The noise generator of a training episode's rows, from its name (stable across runs)."""
    import hashlib

    return np.random.default_rng(int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little"))


class PrivilegedInput:
    """The live side: a controller's privileged values for one observation (needs the track).

    ``reset(seed)`` starts a flight's noise; ``__call__(obs_state, reference_row, next_gate)``.
    """

    def __init__(self, kind: str, track: Track | None = None):
        privileged_dim(kind)
        self.kind, self.track = kind, track
        self.reset(0)

    def reset(self, seed: Any = 0) -> None:
        """Start a flight: a fresh noise generator from ``seed`` and no carried state."""
        self.rng = np.random.default_rng(seed)
        self.carry: dict[str, Any] = {}

    def __call__(self, state: np.ndarray, reference: np.ndarray, next_gate: int | None,
                 t: float | None = None) -> np.ndarray:
        """The rung's values from the simulator's measurement of the next gate (the flight's noise)."""
        track = self._track(next_gate)
        centre, visible = simulated_measurement(self.kind, track, np.array([next_gate]),
                                                np.atleast_2d(np.asarray(state, dtype=float)), self.rng)
        return self.measured(state, reference, next_gate, 0.0 if t is None else t, centre[0], bool(visible[0]))

    def measured(self, state: np.ndarray, reference: np.ndarray, next_gate: int | None, t: float,
                 centre: np.ndarray, visible: bool) -> np.ndarray:
        """The rung's values from a measurement of the gate (body-frame centre, m), a front end's or simulated."""
        track = self._track(next_gate)
        if privileged_dim(self.kind) == 0:
            return np.zeros(0, dtype=np.float32)
        return features_from_measurement(self.kind, track, np.array([next_gate]), state, reference,
                                         np.asarray(centre)[None], np.array([visible]), np.array([t]),
                                         self.carry)[0]

    def _track(self, next_gate: int | None) -> Track:
        if self.track is None or next_gate is None:
            raise ValueError(f"the privileged input {self.kind!r} needs the track and the race's next gate "
                             "(a controller trained on a ladder rung flies in the simulator only)")
        return self.track

