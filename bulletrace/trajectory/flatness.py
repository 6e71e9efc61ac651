"""Differential flatness of the quadrotor: attitude, body rates and thrust from (p, ψ) derivatives."""

from __future__ import annotations

import numpy as np

from bulletrace.geometry import GRAVITY


def flat_to_attitude(v: np.ndarray, a: np.ndarray, j: np.ndarray, yaw: np.ndarray,
                     yaw_rate: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Attitude q (N,4) wxyz body->world, body rates ω (N,3) rad/s body frame, thrust c (N,) m/s².

    From world-frame v, a, j (N,3) and yaw ψ (N,) rad; ψ̇ defaults to the heading rate
    of the horizontal velocity (ψ = atan2(vy, vx)). The standard map: c = |a + g e3|,
    z_b = (a + g e3)/c, x_c = (cos ψ, sin ψ, 0), y_b = z_b × x_c / |z_b × x_c|,
    x_b = y_b × z_b, i.e. R = Rz(ψ) Rx(φ) Ry(θ). y_b stays horizontal and perpendicular to
    the heading, so the heading x_c lies in the body x-z plane: the forward camera sees
    the direction of horizontal motion on its image's vertical centre line. (The body x
    axis's own horizontal projection, ``geometry.yaw_of(q)``, deviates from ψ by
    atan(sin φ tan θ) when the drone is both rolled and pitched.)
    Rates: ωx = -ż_b·y_b, ωy = ż_b·x_b with ż_b = (j - (z_b·j) z_b)/c, and the exact
    ωz = (ωx (x_c·z_b) + ψ̇ (y_b·y_c)) / (x_c·x_b) (from ẏ_b·x_c = -y_b·ẋ_c), which is
    the usual ψ̇ z_w·z_b at zero pitch. q is continuous in time when ψ is. Valid for |θ| < 90°.
    """
    vx, vy = v[:, 0], v[:, 1]
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2] + GRAVITY
    if yaw_rate is None:
        yaw_rate = (vx * ay - vy * ax) / np.maximum(vx * vx + vy * vy, 1e-9)
    c = np.sqrt(ax * ax + ay * ay + az * az)
    a0, a3 = np.cos(0.5 * yaw), np.sin(0.5 * yaw)
    cy, sy = a0 * a0 - a3 * a3, 2.0 * a0 * a3
    # z_b in the yaw frame: (sin θ, -sin φ cos θ, cos φ cos θ).
    zx = (cy * ax + sy * ay) / c
    zy = (cy * ay - sy * ax) / c
    zz = az / c
    cth = np.sqrt(zy * zy + zz * zz)
    sth = zx
    sphi, cphi = -zy / cth, zz / cth
    ct = np.sqrt(0.5 * (1.0 + cth))
    st = sth / (2.0 * ct)
    cp = np.sqrt(0.5 * (1.0 + cphi))
    sp = sphi / (2.0 * cp)
    m0, m1, m2, m3 = a0 * cp, a0 * sp, a3 * sp, a3 * cp  # qz(ψ) ⊗ qx(φ)
    q = np.column_stack([m0 * ct - m2 * st, m1 * ct - m3 * st, m0 * st + m2 * ct, m3 * ct + m1 * st])
    # ż_b = (j - (z_b·j) z_b) / c, in the yaw frame.
    jx = cy * j[:, 0] + sy * j[:, 1]
    jy = cy * j[:, 1] - sy * j[:, 0]
    jz = j[:, 2]
    dot = zx * jx + zy * jy + zz * jz
    hx, hy, hz = (jx - dot * zx) / c, (jy - dot * zy) / c, (jz - dot * zz) / c
    # Body axes in the yaw frame: x_b = (cθ, sφ sθ, -cφ sθ), y_b = (0, cφ, sφ).
    wx = -(cphi * hy + sphi * hz)
    wy = cth * hx + sth * (sphi * hy - cphi * hz)
    wz = (wx * sth + yaw_rate * cphi) / cth
    return q, np.column_stack([wx, wy, wz]), c
