"""The same camera flight in gym-pybullet-drones and in bulletrace, measured in one run: the cost
of a flight against a known simulator.

gym-pybullet-drones is never a dependency: :func:`scratch_venv` makes a virtualenv of its own
(default ``~/.cache/bulletrace/gpd-venv``), installs the package from ``source`` (a pip
requirement: a path to a checkout, ``git+https://github.com/utiasDSL/gym-pybullet-drones``, or a
name on the index) without its declared dependencies, then only what ``CtrlAviary`` and
``DSLPIDControl`` import, with this environment's PyBullet version, so both sides render with the
same TinyRenderer. :mod:`bulletrace.bench.gpd_side` flies there; the bulletrace side flies here.

The flight: the flat track's lap ``train_00`` with the FPV camera at 400×300 and 15 Hz, in the
same scene (the track's gates). bulletrace: the MPC expert at racing speed (physics 500 Hz, rate
controller and motor model, the painted room). gym-pybullet-drones: its PID tracking the lap's
path slowed ``slow_down`` times (6: its PID follows it within centimetres; at 3 the 27 g
Crazyflie falls within a second), its defaults otherwise (physics and control at 240 Hz). Both
render the same frames per simulated second, so their real-time factors compare.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as pb

from bulletrace.control.mpc import MPCExpert
from bulletrace.files import cache_root, write_text_atomic
from bulletrace.flights.rollout import RolloutConfig, rollout
from bulletrace.sim.camera import CameraConfig
from bulletrace.sim.scenery import gate_urdf_file
from bulletrace.sim.track import load_track
from bulletrace.sim.world import World, WorldConfig
from bulletrace.trajectory import lap_dir, load_lap

#: What gym-pybullet-drones' CtrlAviary and DSLPIDControl import beyond the standard library.
GPD_RUNTIME = ("numpy", "scipy", "gymnasium", "transforms3d", "pillow", "setuptools<81")


class BenchSetupError(ValueError):
    """The scratch virtualenv could not be made or gym-pybullet-drones not installed in it (the
    source given is the usual cause: a user's error, said in one line).
    """


def _pip(python: Path, *args: str) -> None:
    done = subprocess.run([str(python), "-m", "pip", "install", "--disable-pip-version-check", "-q", *args],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise BenchSetupError(f"pip install {' '.join(args)} failed in {python.parent.parent}: "
                              f"{done.stderr.strip().splitlines()[-1] if done.stderr.strip() else done.returncode}")


def scratch_venv(source: str, venv: Path | None = None) -> Path:
    """The virtualenv's python with gym-pybullet-drones from ``source`` (made or updated as needed).

    A marker file records the source installed; another source reinstalls the package.
    """
    venv = venv or cache_root() / "gpd-venv"
    python = venv / "bin" / "python"
    marker = venv / "bulletrace-gpd-source.txt"
    if not python.exists():
        done = subprocess.run([sys.executable, "-m", "venv", str(venv)], capture_output=True, text=True)
        if done.returncode != 0:
            raise BenchSetupError(f"python -m venv {venv} failed: {done.stderr.strip()}")
        _pip(python, f"pybullet=={metadata.version('pybullet')}", *GPD_RUNTIME)
    if not marker.exists() or marker.read_text() != source:
        _pip(python, "--no-deps", "--force-reinstall", source)
        write_text_atomic(marker, source)
    return python


def _scene(track: Any) -> list[dict[str, Any]]:

    return [{"urdf": str(gate_urdf_file(float(track.sizes[i]), track.frame_width)),
             "pos": track.positions[i].tolist(),
             "quat": list(pb.getQuaternionFromEuler([0.0, 0.0, float(track.yaws[i])]))}
            for i in range(track.n_gates)]


def _flat_lap(lap_name: str) -> tuple[Any, Any]:
    """The flat track and its reference lap ``lap_name``."""
    track = load_track("flat")
    return track, load_lap(lap_dir("flat") / f"{lap_name}.csv", track)


def bulletrace_flight(lap_name: str = "train_00", width: int = 400, height: int = 300,
                      camera_hz: float = 15.0) -> dict[str, Any]:
    """The MPC expert flying the flat lap with the camera: real-time factor and where the time went."""
    track, lap = _flat_lap(lap_name)
    with World(track, WorldConfig(camera=CameraConfig(width=width, height=height))) as world:
        start = time.perf_counter()
        ep = rollout(world, MPCExpert(), reference=lap, config=RolloutConfig(camera_hz=camera_hz))
        wall = time.perf_counter() - start
    sim = float(ep.t[-1] - ep.t[0])
    return {"sim_s": sim, "wall_s": wall, "realtime_factor": sim / wall, "frames": len(ep.frame_t),
            "render_s": ep.wall_s["render"], "frames_per_s_rendering": len(ep.frame_t) / ep.wall_s["render"],
            "parts_s": ep.wall_s, "gates": ep.gates_passed, "physics_hz": world.cfg.physics_hz}


def gpd_flight(python: Path, lap_name: str = "train_00", width: int = 400, height: int = 300,
               camera_hz: float = 15.0, slow_down: float = 6.0) -> dict[str, Any]:
    """gym-pybullet-drones' flight along the same lap's path (slowed ``slow_down`` ×), run in ``python``."""
    track, lap = _flat_lap(lap_name)
    t = np.arange(lap.t0, lap.t_end, 0.01)
    s = lap.sample(t)
    settings = {"t": ((t - t[0]) * slow_down).tolist(), "p": np.asarray(s.p).tolist(),
                "v": (np.asarray(s.v) / slow_down).tolist(), "gates": _scene(track),
                "width": width, "height": height, "camera_hz": camera_hz}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp, "settings.json")
        path.write_text(json.dumps(settings))
        script = Path(__file__).with_name("gpd_side.py")
        done = subprocess.run([str(python), str(script), str(path)], capture_output=True, text=True,
                              env={**os.environ, "OMP_NUM_THREADS": "1"})
    if done.returncode != 0:
        last = done.stderr.strip().splitlines()[-1] if done.stderr.strip() else f"exit status {done.returncode}"
        raise BenchSetupError(f"the gym-pybullet-drones flight failed in {python}: {last}")
    out: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    out["slow_down"] = slow_down
    return out


def side_by_side(source: str, venv: Path | None = None, lap_name: str = "train_00") -> dict[str, Any]:
    """Both flights, one after the other in this run (set up first): each one's figures and the ratios."""
    python = scratch_venv(source, venv)
    ours = bulletrace_flight(lap_name)
    theirs = gpd_flight(python, lap_name)
    return {"bulletrace": ours, "gym_pybullet_drones": theirs, "source": source,
            "realtime_factor_ratio": ours["realtime_factor"] / theirs["realtime_factor"],
            "rendering_fps_ratio": ours["frames_per_s_rendering"] / theirs["frames_per_s_rendering"]}
