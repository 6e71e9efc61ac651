"""Rotations and frames. bulletrace quaternions are (w, x, y, z); PyBullet's are (x, y, z, w).

Convert only at the PyBullet boundary with :func:`quat_to_pybullet` and
:func:`quat_from_pybullet`. Rotation matrices map body-frame vectors to the world
frame (``v_world = R @ v_body``).
"""

from __future__ import annotations

import math

import numpy as np

GRAVITY = 9.81  # m/s², along world -z


def quat_to_pybullet(q_wxyz) -> tuple[float, float, float, float]:
    w, x, y, z = q_wxyz
    return (float(x), float(y), float(z), float(w))


def quat_from_pybullet(q_xyzw) -> np.ndarray:
    x, y, z, w = q_xyzw
    return np.array([w, x, y, z], dtype=float)


def quat_normalize(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of (w, x, y, z) quaternions (broadcasts over leading axes)."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (…, 3, 3) from unit quaternion(s) (…, 4) in (w, x, y, z)."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    r = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return r.reshape(r.shape[:-1] + (3, 3))


def rot_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w ≥ 0 from rotation matrix/matrices (…, 3, 3)."""
    r = np.asarray(r, dtype=float)
    flat = r.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, m in enumerate(flat):
        tr = m[0, 0] + m[1, 1] + m[2, 2]
        if tr > 0:
            s = 2.0 * math.sqrt(tr + 1.0)
            q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
            s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
            q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
        elif m[1, 1] > m[2, 2]:
            s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
            q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
        else:
            s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
            q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
        q = np.asarray(q)
        out[i] = q / np.linalg.norm(q) * (1.0 if q[0] >= 0 else -1.0)
    return out.reshape(r.shape[:-2] + (4,))


def quat_from_axis_angle(axis, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    h = 0.5 * angle
    return np.concatenate([[math.cos(h)], math.sin(h) * axis])


def quat_from_yaw(yaw: float) -> np.ndarray:
    """Rotation about world z by ``yaw`` (rad)."""
    return np.array([math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)])


def yaw_of(q: np.ndarray) -> float:
    """Heading (rad) of the body x axis projected on the horizontal plane."""
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def quat_integrate(q: np.ndarray, omega_body: np.ndarray, dt: float) -> np.ndarray:
    """Advance q by body rates ω (rad/s) held for ``dt`` seconds (exact for constant ω)."""
    w = np.asarray(omega_body, dtype=float)
    n = float(np.linalg.norm(w))
    if n < 1e-12:
        return np.asarray(q, dtype=float)
    dq = quat_from_axis_angle(w / n, n * dt)
    return quat_normalize(quat_mul(q, dq))


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=float)


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=float)


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=float)


def skew(v) -> np.ndarray:
    """Cross-product matrix [v]× (3, 3), so that ``skew(a) @ b == np.cross(a, b)``."""
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def quat_exp(rotvec) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of the rotation vector ``rotvec`` (axis × angle, rad)."""
    r = np.asarray(rotvec, dtype=float)
    n = float(np.linalg.norm(r))
    if n < 1e-12:
        return quat_normalize(np.concatenate([[1.0], 0.5 * r]))
    return np.concatenate([[math.cos(0.5 * n)], math.sin(0.5 * n) / n * r])


def quat_log(q) -> np.ndarray:
    """Rotation vector (3,) rad of unit quaternion ``q`` (w, x, y, z); the shorter way round."""
    q = np.asarray(q, dtype=float)
    if q[0] < 0:
        q = -q
    s = float(np.linalg.norm(q[1:]))
    if s < 1e-12:
        return 2.0 * q[1:]
    return 2.0 * math.atan2(s, q[0]) / s * q[1:]


def quat_conj(q) -> np.ndarray:
    """Conjugate (inverse, for a unit quaternion) of ``q`` (w, x, y, z)."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., :1], -q[..., 1:]], axis=-1)


def attitude_error_deg(q_est, q_true) -> np.ndarray:
    """Angle (deg) of the rotation between attitudes (…, 4) and (…, 4), in [0, 180]."""
    d = np.abs(np.sum(np.asarray(q_est, dtype=float) * np.asarray(q_true, dtype=float), axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(d, 0.0, 1.0)))
