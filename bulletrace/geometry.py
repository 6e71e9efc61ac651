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
    """Our (w, x, y, z) quaternion as PyBullet's (x, y, z, w)."""
    w, x, y, z = q_wxyz
    return (float(x), float(y), float(z), float(w))


def quat_from_pybullet(q_xyzw) -> np.ndarray:
    """PyBullet's (x, y, z, w) quaternion as our (w, x, y, z) array."""
    x, y, z, w = q_xyzw
    return np.array([w, x, y, z], dtype=float)


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) scaled to unit norm."""
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def sign_continuous_quats(q: np.ndarray, anchor: np.ndarray | None = None) -> np.ndarray:
    """Quaternion rows (N, 4) with signs flipped so consecutive rows have a non-negative dot product.

    q and -q are the same rotation; this picks the sign-continuous sequence starting from
    row 0's sign, or, with ``anchor`` (4,), the one whose row 0 lies in ``anchor``'s
    hemisphere. The rows are not normalised (normalise first where needed).
    """
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    signs = np.concatenate([[1.0], np.cumprod(np.where(dots < 0, -1.0, 1.0))])
    if anchor is not None and float(q[0] @ anchor) < 0:
        signs = -signs
    return q * signs[:, None]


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
    """Unit quaternion (w, x, y, z) with w ≥ 0 from rotation matrix/matrices (…, 3, 3).

    Shepperd's method: each matrix uses the formula of its largest quaternion component
    (the largest of 1 + trace, 1 + 2 r00 - trace, …), which keeps the division well conditioned.
    """
    r = np.asarray(r, dtype=float)
    m = r.reshape(-1, 3, 3)
    d = np.einsum("nii->ni", m)
    tr = d.sum(axis=1)
    four_sq = np.empty((len(m), 4))  # 4 q_i², i = w, x, y, z
    four_sq[:, 0] = 1.0 + tr
    four_sq[:, 1:] = 1.0 + 2.0 * d - tr[:, None]
    k = four_sq.argmax(axis=1)
    rows = np.arange(len(m))
    s = 2.0 * np.sqrt(four_sq[rows, k])  # 4 |q_k|
    # u: r21 - r12, r02 - r20, r10 - r01 (4 w x, 4 w y, 4 w z), r01 + r10, r02 + r20, r12 + r21.
    u = np.stack([m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1],
                  m[:, 0, 1] + m[:, 1, 0], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1]], axis=1)
    q = u[rows[:, None], _SHEPPERD[k]] / s[:, None]
    q[rows, k] = 0.25 * s
    q *= np.where(q[:, :1] >= 0, 1.0, -1.0) / np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(r.shape[:-2] + (4,))


# For the largest component k, which entry of u gives 4 q_k q_i for each i (k's own is replaced).
_SHEPPERD = np.array([[0, 0, 1, 2], [0, 0, 3, 4], [1, 3, 0, 5], [2, 4, 5, 0]])


def quat_from_axis_angle(axis, angle: float) -> np.ndarray:
    """The (w, x, y, z) rotation by ``angle`` rad about ``axis`` (3,; normalised here)."""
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
