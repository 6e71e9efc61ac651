"""A scripted waypoint pilot: cascaded position -> attitude -> body-rate control.

Used by the demo before a learned or MPC controller flies, and as a simple policy
for tests. Position/velocity PD gives a desired acceleration; the thrust direction
and a yaw setpoint give the desired attitude; the attitude error (body frame) times
a gain gives the body-rate command. Output: (c m/s², ωx, ωy, ωz rad/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bulletrace.geometry import GRAVITY, quat_to_rot
from bulletrace.types import Observation


@dataclass
class Waypoint:
    """Go to ``position`` (world, m) facing ``yaw`` (rad); next waypoint after ``hold`` s within ``radius`` m."""

    position: tuple[float, float, float]
    yaw: float
    radius: float = 0.3
    hold: float = 0.0


def vee(m: np.ndarray) -> np.ndarray:
    """The vector (3,) of a skew-symmetric matrix (3, 3): the inverse of the hat map."""
    return np.array([m[2, 1], m[0, 2], m[1, 0]])


def attitude_command(p, q, v, a_des, yaw_des: float, k_att: float = 8.0, max_rate: float = 6.0,
                     max_tilt: float = math.radians(45)) -> np.ndarray:
    """(c, ω) that steers towards acceleration ``a_des`` (world m/s²) with heading ``yaw_des``."""
    f = np.asarray(a_des, dtype=float) + [0.0, 0.0, GRAVITY]
    # Limit the tilt so a large horizontal demand cannot flip the drone.
    horiz = np.linalg.norm(f[:2])
    if f[2] < 1.0:
        f[2] = 1.0
    if horiz > f[2] * math.tan(max_tilt):
        f[:2] *= f[2] * math.tan(max_tilt) / horiz
    r = quat_to_rot(q)
    z_des = f / np.linalg.norm(f)
    x_c = np.array([math.cos(yaw_des), math.sin(yaw_des), 0.0])
    y_des = np.cross(z_des, x_c)
    y_des /= np.linalg.norm(y_des)
    x_des = np.cross(y_des, z_des)
    r_des = np.stack([x_des, y_des, z_des], axis=1)
    e = 0.5 * vee(r_des.T @ r - r.T @ r_des)
    omega = np.clip(-k_att * e, -max_rate, max_rate)
    c = float(f @ r[:, 2])
    return np.array([max(c, 0.0), *omega])


class WaypointPilot:
    """Flies through a list of :class:`Waypoint` in order (a :class:`bulletrace.flights.rollout.Policy`)."""

    def __init__(self, waypoints: list[Waypoint], rate_hz: float = 100.0, kp: float = 4.0, kd: float = 3.0,
                 max_speed: float = 4.0):
        self.waypoints = waypoints
        self.rate_hz = rate_hz
        self.kp, self.kd, self.max_speed = kp, kd, max_speed
        self.reset()

    def reset(self) -> None:
        """Start again from the first waypoint."""
        self.index = 0
        self._arrived_t: float | None = None

    def act(self, obs: Observation) -> np.ndarray:
        """The command towards the current waypoint (c m/s², body rates rad/s)."""
        s = obs.state
        p, q, v = s[0:3], s[3:7], s[7:10]
        wp = self.waypoints[self.index]
        target = np.asarray(wp.position, dtype=float)
        if np.linalg.norm(target - p) < wp.radius and self.index < len(self.waypoints) - 1:
            self._arrived_t = obs.t if self._arrived_t is None else self._arrived_t
            if obs.t - self._arrived_t >= wp.hold:
                self.index += 1
                self._arrived_t = None
                wp = self.waypoints[self.index]
                target = np.asarray(wp.position, dtype=float)
        # Velocity towards the target, capped, then PD on the velocity error.
        v_des = self.kp / self.kd * (target - p)
        n = np.linalg.norm(v_des)
        if n > self.max_speed:
            v_des *= self.max_speed / n
        a_des = self.kd * (v_des - v)
        return attitude_command(p, q, v, a_des, wp.yaw)
