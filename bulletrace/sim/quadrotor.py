"""The racing quadrotor's low level: body-rate controller, X-configuration allocation, motors.

A command is (c, ωx, ωy, ωz): mass-normalised collective thrust c (m/s², along body
+z) and body rates ω (rad/s, body frame). :class:`RateController` runs at the
physics rate and turns the held command into four rotor thrusts (N), clipped to
[0, max_thrust/4], which pass through a first-order motor lag. :meth:`wrench`
returns the resulting body-frame force and torque that the world applies.

Rotor layout (body frame, x forward, y left), arm length ``l``, d = l/√2::

    0 front-left  (+d, +d)  yaw reaction torque -κ f (its drag turns the body that way)
    1 rear-left   (-d, +d)  +κ f
    2 rear-right  (-d, -d)  -κ f
    3 front-right (+d, -d)  +κ f

The plain-Python arithmetic here is deliberate: the physics step is the hot path
and numpy's per-call overhead on 3-vectors would dominate it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from bulletrace.config import ConfigError

GRAVITY_M_S2 = 9.81
# Plausible ranges for a racing quadrotor (the defaults are the paper's 1 kg drone). Outside
# them the rate controller's gains, the motor model and the MPC's limits stop meaning
# anything (a 1e-9 kg body or a 1e9 s motor lag integrate to nonsense, not to a crash).
LIMITS: dict[str, tuple[float, float, str]] = {
    "mass": (0.05, 20.0, "kg"),  # tiny whoop ... heavy-lift
    "arm_length": (0.02, 1.0, "m"),
    "inertia": (1e-6, 1.0, "kg m²"),  # each principal moment
    "max_thrust": (0.1, 2000.0, "N"),
    "max_rate": (0.1, 50.0, "rad/s"),  # 50 rad/s = 8 turns a second
    "motor_tau": (0.0, 0.5, "s"),  # rotor lag: 10-50 ms real, 0 = ideal
    "yaw_torque_coeff": (1e-4, 0.2, "m"),
    "rate_gain": (0.1, 1000.0, "1/s"),
    "linear_drag": (0.0, 100.0, "N/(m/s)"),
}


@dataclass
class QuadrotorConfig:
    """Physical and low-level control parameters. Defaults: the paper's racing drone."""

    mass: float = 1.0  # kg
    arm_length: float = 0.17  # m, centre to rotor
    inertia: tuple[float, float, float] = (0.0025, 0.0021, 0.0043)  # kg m², principal axes
    max_thrust: float = 21.7  # N, all four rotors together
    max_rate: float = 6.0  # rad/s, commanded body rates are clipped to this
    motor_tau: float = 0.03  # s, first-order rotor-thrust lag (0 = instantaneous)
    yaw_torque_coeff: float = 0.016  # m, rotor drag torque per newton of thrust
    rate_gain: tuple[float, float, float] = (25.0, 25.0, 12.0)  # 1/s, P gain on body-rate error
    linear_drag: tuple[float, float, float] = (0.0, 0.0, 0.0)  # N/(m/s), body axes, optional

    def validate(self, source: str, prefix: str) -> None:
        """ConfigError naming ``source`` and the field for the first setting out of range."""
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            values = v if isinstance(v, (tuple, list)) else (v,)
            if len(values) != (3 if isinstance(v, (tuple, list)) else 1) or not all(
                    isinstance(x, (int, float, np.floating, np.integer)) and not isinstance(x, bool)
                    and math.isfinite(x) for x in values):
                expected = "three finite numbers" if isinstance(v, (tuple, list)) else "a finite number"
                raise ConfigError(source, prefix + f.name, expected, v)
        for name in ("mass", "arm_length", "max_thrust", "max_rate"):
            if not getattr(self, name) > 0:
                raise ConfigError(source, prefix + name, "a positive number", getattr(self, name))
        if any(not j > 0 for j in self.inertia):
            raise ConfigError(source, prefix + "inertia", "three positive moments of inertia", self.inertia)
        if not self.motor_tau >= 0:
            raise ConfigError(source, prefix + "motor_tau", "a time constant >= 0 s", self.motor_tau)
        if any(not g > 0 for g in self.rate_gain):
            raise ConfigError(source, prefix + "rate_gain", "three positive gains (1/s)", self.rate_gain)
        if any(not d >= 0 for d in self.linear_drag):
            raise ConfigError(source, prefix + "linear_drag", "three drag coefficients >= 0", self.linear_drag)
        if not self.yaw_torque_coeff > 0:
            raise ConfigError(source, prefix + "yaw_torque_coeff",
                              "a coefficient > 0 m (rotor drag torque per newton; without it the motor "
                              "allocation is singular and yaw cannot be controlled)", self.yaw_torque_coeff)
        cond = float(np.linalg.cond(allocation_matrix(self.arm_length, self.yaw_torque_coeff)))
        if not cond <= MAX_ALLOCATION_CONDITION:
            # Singular values are 2, 2 l/sqrt(2) (twice) and 2 kappa: blame the one furthest from 1.
            d = self.arm_length / math.sqrt(2.0)
            name = "arm_length" if abs(math.log(d)) > abs(math.log(self.yaw_torque_coeff)) else "yaw_torque_coeff"
            raise ConfigError(source, prefix + name,
                              f"arm_length and yaw_torque_coeff that keep the motor allocation matrix "
                              f"well conditioned (condition number {cond:.3g} > {MAX_ALLOCATION_CONDITION:g})",
                              getattr(self, name))
        if not self.max_thrust > 9.81 * self.mass:
            raise ConfigError(source, prefix + "max_thrust", f"more than the weight ({9.81 * self.mass:.2f} N)",
                              self.max_thrust)
        for name, (lo, hi, unit) in LIMITS.items():
            v = getattr(self, name)
            if not all(lo <= x <= hi for x in (v if isinstance(v, (tuple, list)) else (v,))):
                raise ConfigError(source, prefix + name, f"{'values' if isinstance(v, (tuple, list)) else 'a value'} "
                                  f"in [{lo:g}, {hi:g}] {unit} (a racing quadrotor; see quadrotor.LIMITS)", v)
        if not self.max_thrust / (self.mass * GRAVITY_M_S2) <= 20:
            raise ConfigError(source, prefix + "max_thrust", f"a thrust-to-weight ratio of at most 20 (a racing "
                              f"quadrotor reaches 5-12; {self.max_thrust:g} N for {self.mass:g} kg)", self.max_thrust)

    @property
    def max_collective(self) -> float:
        """Largest mass-normalised collective thrust (m/s²)."""
        return self.max_thrust / self.mass


MAX_ALLOCATION_CONDITION = 1e6  # the defaults give 62.5


def allocation_matrix(arm_length: float, yaw_torque_coeff: float) -> np.ndarray:
    """(4, 4) map from rotor thrusts to (T, τx, τy, τz) for the rotor layout of the module docstring."""
    d = arm_length / math.sqrt(2.0)
    k = yaw_torque_coeff
    rotors = ((d, d, -k), (-d, d, k), (-d, -d, -k), (d, -d, k))
    # Rows: total thrust, τx = Σ y f, τy = -Σ x f, τz = Σ s κ f.
    return np.array([[1.0] * 4, [y for _, y, _ in rotors], [-x for x, _, _ in rotors], [s for _, _, s in rotors]])


class RateController:
    """Body-rate P controller + allocation + motor lag, stepped at the physics rate."""

    def __init__(self, config: QuadrotorConfig, dt: float):
        self.cfg = config
        self.dt = dt
        d = config.arm_length / math.sqrt(2.0)
        k = config.yaw_torque_coeff
        self._rotors = ((d, d, -k), (-d, d, k), (-d, -d, -k), (d, -d, k))
        self._alloc = np.linalg.inv(allocation_matrix(config.arm_length, k)).tolist()
        self._f_max = config.max_thrust / 4.0
        self._alpha = 1.0 if config.motor_tau <= 0 else 1.0 - math.exp(-dt / config.motor_tau)
        self.thrusts = [0.0] * 4  # actual rotor thrusts after the lag, N
        self.command = (0.0, 0.0, 0.0, 0.0)

    def reset(self, hover: bool = True) -> None:
        """Set the rotors to hover thrust (or zero) and the held command to hover."""
        f = self.cfg.mass * 9.81 / 4.0 if hover else 0.0
        self.thrusts = [f] * 4
        self.command = (9.81 if hover else 0.0, 0.0, 0.0, 0.0)

    def set_command(self, command) -> None:
        """Hold (c m/s², ωx, ωy, ωz rad/s) until the next call; rates clipped to ±max_rate."""
        c, wx, wy, wz = (float(v) for v in command)
        m = self.cfg.max_rate
        self.command = (c, min(max(wx, -m), m), min(max(wy, -m), m), min(max(wz, -m), m))

    def step(self, omega_body) -> tuple[float, float, float, float]:
        """Advance the motors one physics step; returns (T N, τx, τy, τz N m) in the body frame.

        ``omega_body`` is the current body rate (rad/s, body frame).
        """
        c, wdx, wdy, wdz = self.command
        wx, wy, wz = omega_body
        jx, jy, jz = self.cfg.inertia
        gx, gy, gz = self.cfg.rate_gain
        # J K (ω_d - ω) + ω × J ω
        tx = jx * gx * (wdx - wx) + (wy * jz * wz - wz * jy * wy)
        ty = jy * gy * (wdy - wy) + (wz * jx * wx - wx * jz * wz)
        tz = jz * gz * (wdz - wz) + (wx * jy * wy - wy * jx * wx)
        u = (self.cfg.mass * c, tx, ty, tz)
        al, fmax, f = self._alpha, self._f_max, self.thrusts
        total = tau_x = tau_y = tau_z = 0.0
        for i, (row, (x, y, s)) in enumerate(zip(self._alloc, self._rotors)):
            fc = row[0] * u[0] + row[1] * u[1] + row[2] * u[2] + row[3] * u[3]
            fc = 0.0 if fc < 0.0 else (fmax if fc > fmax else fc)
            fi = f[i] + al * (fc - f[i])
            f[i] = fi
            total += fi
            tau_x += y * fi
            tau_y -= x * fi
            tau_z += s * fi
        return total, tau_x, tau_y, tau_z


def quat_wxyz_to_rot_list(w: float, x: float, y: float, z: float) -> tuple:
    """Row-major rotation matrix (9 floats) of a unit quaternion, body -> world (hot path)."""
    return (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))
