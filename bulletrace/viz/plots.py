"""Figures a person looks at: the track from above with flown paths, tracking errors."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from bulletrace.sim.track import Track  # noqa: E402


def save_figure(fig, path: str | Path) -> Path:
    """Lay out and write a Matplotlib figure as a PNG (folders made), then close it."""
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


# Flown paths' colours: the default cycle without orange (the gates) and grey (the reference, the arena).
PATH_COLOURS = ("tab:blue", "tab:green", "tab:purple", "tab:red", "tab:cyan", "tab:brown", "tab:pink", "tab:olive",
                "navy", "darkgreen", "indigo", "darkred")


def draw_track(ax, track: Track) -> None:
    """Gates as bars across their opening with an arrow along the flight direction, numbered on
    the side away from the track's centre; a gate with others within 4 m (the crossing) is
    numbered on the side away from their middle, so the numbers of a cluster spread apart.
    """
    centre = track.positions[:, :2].mean(axis=0)
    gaps = np.linalg.norm(track.positions[:, None, :2] - track.positions[None, :, :2], axis=2)
    np.fill_diagonal(gaps, np.inf)
    for i in range(track.n_gates):
        g, lat, n = track.positions[i], track.laterals[i], track.normals[i]
        h = track.sizes[i] / 2 + track.frame_width
        a, b = g - h * lat, g + h * lat
        ax.plot([a[0], b[0]], [a[1], b[1]], color="tab:orange", lw=3, solid_capstyle="butt", zorder=2)
        ax.arrow(g[0], g[1], 1.2 * n[0], 1.2 * n[1], head_width=0.5, color="k", lw=0.8, length_includes_head=True,
                 zorder=3)
        side = lat[:2] if np.dot(g[:2] + lat[:2] - centre, g[:2] - centre) >= np.dot(
            g[:2] - lat[:2] - centre, g[:2] - centre) else -lat[:2]
        near = gaps[i] < 4.0
        if near.any():  # away from the cluster's middle, so the crossing's four numbers spread out
            away = g[:2] - np.vstack([track.positions[near, :2], g[:2]]).mean(axis=0)
            where = g[:2] + 2.6 * away / max(np.linalg.norm(away), 1e-9)
        else:
            where = g[:2] + 2.2 * side
        ax.annotate(str(i), where, ha="center", va="center", fontsize=8, fontweight="bold", color="black",
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "tab:orange", "lw": 0.6}, zorder=6)
    lo, hi = track.arena.low, track.arena.high
    ax.add_patch(plt.Rectangle((float(lo[0]), float(lo[1])), float(hi[0] - lo[0]), float(hi[1] - lo[1]), fill=False,
                               ls="--", color="grey", lw=1))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def top_down(path: str | Path, track: Track, paths: dict[str, np.ndarray], title: str = "") -> Path:
    """Write a PNG of the track from above (and the altitude along each path below it) with named
    (N, 3) position paths. Paths named like "reference" are thin grey dashes under the flown ones;
    each flown path starts at a circle and ends at a cross.
    """
    fig, (ax, az) = plt.subplots(2, 1, figsize=(10, 7.5), dpi=120, gridspec_kw={"height_ratios": [3, 1]})
    draw_track(ax, track)
    colours = iter(PATH_COLOURS * (1 + len(paths) // len(PATH_COLOURS)))
    gates_along: np.ndarray | None = None  # the gates' distances along the first path that has heights
    for name, p in paths.items():
        p = np.asarray(p)
        p = p[np.isfinite(p[:, 0])]
        if not len(p):
            continue
        dist = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1))])
        if gates_along is None and p.shape[1] > 2:
            gates_along = _gate_distances(track, p, dist)
        if "ref" in name.lower():  # on top of the flown paths, thin, so both stay visible
            ax.plot(p[:, 0], p[:, 1], lw=0.9, ls="--", color="0.2", label=name, zorder=5)
            if p.shape[1] > 2:
                az.plot(dist, p[:, 2], lw=0.9, ls="--", color="0.2", label=name, zorder=5)
            continue
        c = next(colours)
        ax.plot(p[:, 0], p[:, 1], lw=1.6, label=name, color=c, zorder=4)
        ax.plot(*p[0, :2], "o", color=c, ms=6, zorder=5)
        ax.plot(*p[-1, :2], "x", color=c, ms=7, mew=2, zorder=5)
        if p.shape[1] > 2:
            az.plot(dist, p[:, 2], lw=1.4, color=c)
    if paths:
        ax.legend(loc="upper right", fontsize=8)
    if gates_along is not None:  # each gate's opening (bottom to top) where the path passes it
        half = track.sizes / 2
        az.errorbar(gates_along, track.positions[:, 2], yerr=half, fmt="none", ecolor="tab:orange", elinewidth=3,
                    alpha=0.7, zorder=1)
        for i, d in enumerate(gates_along):
            az.annotate(str(i), (d, track.positions[i, 2] - half[i]), xytext=(0, -2), textcoords="offset points",
                        ha="center", va="top", fontsize=7)
    az.set(xlabel="distance along the path [m]", ylabel="z [m]",
           title="altitude (orange bars: each gate's opening, where the first path passes it)")
    az.grid(alpha=0.3)
    ax.set_title(title)
    return save_figure(fig, path)


def _gate_distances(track: Track, p: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """(n_gates,) distance along path ``p`` (N, 3) at its closest approach to each gate, in gate order
    (each searched after the previous one's, so a path that crosses itself finds the right pass).
    """
    out, start = [], 0
    for g in track.positions:
        d = np.linalg.norm(p[start:, :2] - g[:2], axis=1)
        k = start + int(np.argmin(d)) if len(d) else len(p) - 1
        out.append(dist[k])
        start = min(k + 1, len(p) - 1)
    return np.asarray(out)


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
    return save_figure(fig, path)
