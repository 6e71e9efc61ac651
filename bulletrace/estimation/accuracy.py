"""How good a flight's state estimate was, from its episode (``state`` true, ``estimate`` estimated).

Figures (the usual ones of visual-inertial odometry, ADR-VINS' and OpenVINS' among them):

- ``ate_m``: position RMS over the flight (absolute trajectory error, no alignment: the estimate
  starts from the known start and is flown on, so any offset is the estimator's);
- ``vel_rms_m_s``: velocity RMS;
- ``yaw_drift_deg``: the yaw error at the end of the flight, and ``yaw_rms_deg`` over it;
- ``final_err_pct``: the position error at the end in % of the distance flown (odometry's figure).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from bulletrace.geometry import quat_to_rot


def _yaw(q: np.ndarray) -> np.ndarray:
    r = quat_to_rot(q)
    return np.arctan2(r[:, 1, 0], r[:, 0, 0])


def estimate_accuracy(state: np.ndarray, estimate: np.ndarray) -> dict[str, float]:
    """The figures above for one flight: true and estimated states (N, 13), rows at the same times."""
    state, estimate = np.atleast_2d(np.asarray(state, float)), np.atleast_2d(np.asarray(estimate, float))
    if state.shape != estimate.shape or state.shape[1] != 13 or len(state) < 2:
        raise ValueError(f"expected true and estimated states of one shape (N >= 2, 13), got {state.shape} "
                         f"and {estimate.shape}")
    dp = np.linalg.norm(estimate[:, 0:3] - state[:, 0:3], axis=1)
    dv = np.linalg.norm(estimate[:, 7:10] - state[:, 7:10], axis=1)
    dyaw = np.degrees(np.angle(np.exp(1j * (_yaw(estimate[:, 3:7]) - _yaw(state[:, 3:7])))))
    dist = float(np.linalg.norm(np.diff(state[:, 0:3], axis=0), axis=1).sum())
    return {"ate_m": float(np.sqrt(np.mean(dp**2))), "vel_rms_m_s": float(np.sqrt(np.mean(dv**2))),
            "yaw_rms_deg": float(np.sqrt(np.mean(dyaw**2))), "yaw_drift_deg": float(abs(dyaw[-1])),
            "final_err_m": float(dp[-1]), "distance_m": dist,
            "final_err_pct": float(100.0 * dp[-1] / dist) if dist > 0 else float("nan")}


def accuracy_table(episodes: dict[str, Any]) -> list[dict[str, Any]]:
    """One row of :func:`estimate_accuracy` per flight with an estimate (``{name: Episode}``)."""
    return [{"flight": name, **estimate_accuracy(ep.state, ep.estimate)}
            for name, ep in episodes.items() if getattr(ep, "estimate", None) is not None]
