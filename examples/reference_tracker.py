"""Bring your own controller: a reference tracker flown under the study's protocol.

A Policy (see bulletrace/flights/user_policy.py for what it receives each tick) that flies the lap's
reference with PD feedback on the position and velocity error plus the reference's acceleration,
through bulletrace's attitude law. It sees the true position, so it is a baseline, not a vision
controller. Evaluate it exactly as the study evaluates the shipped models:

  bulletrace fly --policy examples.reference_tracker:factory --laps test --reps 3 --workers 2
  bulletrace fly --policy examples.reference_tracker:factory --laps test_00     # from an install

(run from the checkout's root, so that ``examples`` imports; results.json, the table, the Wilson
intervals, fpv.mp4 and top_down.png as for any controller).
"""

from __future__ import annotations

import numpy as np

from bulletrace.control.pilot import attitude_command
from bulletrace.geometry import yaw_of
from bulletrace.types import Observation


class ReferenceTracker:
    """PD on (p_ref − p, v_ref − v) plus a_ref, at 100 Hz; commands (c m/s², ωx, ωy, ωz rad/s)."""

    rate_hz = 100.0

    def __init__(self, kp: float = 6.0, kd: float = 4.0):
        self.kp, self.kd = kp, kd

    def reset(self) -> None:
        pass

    def act(self, obs: Observation) -> np.ndarray:
        ref = obs.reference.sample(np.array([obs.t]))
        p, q, v = obs.state[0:3], obs.state[3:7], obs.state[7:10]
        a_des = ref.a[0] + self.kp * (ref.p[0] - p) + self.kd * (ref.v[0] - v)
        return attitude_command(p, q, v, a_des, yaw_of(ref.q[0]), max_tilt=np.radians(70))


def factory() -> ReferenceTracker:
    """What ``--policy examples.reference_tracker:factory`` calls: the policy to fly."""
    return ReferenceTracker()
