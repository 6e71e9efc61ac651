"""Figures a person looks at: the track from above with flown paths, tracking errors."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from bulletrace.track import Track  # noqa: E402


def _save(fig, path: str | Path) -> Path:
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def draw_track(ax, track: Track) -> None:
    """Gates as bars across their opening with an arrow along the flight direction, numbered."""
    for i in range(track.n_gates):
        g, lat, n = track.positions[i], track.laterals[i], track.normals[i]
        h = track.sizes[i] / 2 + track.frame_width
        a, b = g - h * lat, g + h * lat
        ax.plot([a[0], b[0]], [a[1], b[1]], color="tab:orange", lw=3, solid_capstyle="butt")
        ax.arrow(g[0], g[1], 1.2 * n[0], 1.2 * n[1], head_width=0.5, color="k", lw=0.8, length_includes_head=True)
        ax.annotate(str(i), g[:2] + 1.6 * lat[:2] - 1.0 * n[:2], ha="center", va="center", fontsize=8)
    lo, hi = track.arena.low, track.arena.high
    ax.add_patch(plt.Rectangle(lo[:2], *(hi - lo)[:2], fill=False, ls="--", color="grey", lw=1))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def top_down(path: str | Path, track: Track, paths: dict[str, np.ndarray], title: str = "") -> Path:
    """Write a PNG of the track from above with named (N, ≥2) position paths."""
    fig, ax = plt.subplots(figsize=(10, 5.5), dpi=120)
    draw_track(ax, track)
    for name, p in paths.items():
        p = np.asarray(p)
        ok = np.isfinite(p[:, 0])
        ax.plot(p[ok, 0], p[ok, 1], lw=1.4, label=name, ls="--" if "ref" in name.lower() else "-")
    if paths:
        ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def tracking_error(path: str | Path, t: np.ndarray, error: np.ndarray, gate_times=(), title: str = "") -> Path:
    """Write a PNG of position error (m) over time (s), gate crossings marked."""
    fig, ax = plt.subplots(figsize=(8, 3), dpi=120)
    ax.plot(t, error, lw=1.2)
    for i, tg in enumerate(gate_times):
        ax.axvline(tg, color="tab:orange", lw=0.8, alpha=0.7)
        ax.text(tg, ax.get_ylim()[1] * 0.95, str(i), fontsize=7, ha="center")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|p - p_ref| [m]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    return _save(fig, path)
