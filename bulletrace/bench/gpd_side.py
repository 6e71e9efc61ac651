"""The gym-pybullet-drones half of the side-by-side benchmark (see :mod:`bulletrace.bench.gpd`).

Runs in the scratch virtualenv that holds gym-pybullet-drones, so it imports neither bulletrace nor
anything the virtualenv lacks: ``python gpd_side.py SETTINGS.json`` prints one JSON line.

The flight is what a gym-pybullet-drones user writes for an FPV camera: ``CtrlAviary`` (its
defaults: Crazyflie 2.x, PyBullet physics at 240 Hz, control at 48 Hz), ``DSLPIDControl`` tracking
a path, and the drone's own camera (``_getDroneImages``, its 60° square-aspect projection and
shadows) at the settings' size and rate. The scene adds bulletrace's gates (their URDF files and
poses are in the settings) to the aviary's ground plane.
"""

from __future__ import annotations

import json
import sys
import time
from importlib import metadata

import numpy as np
import pybullet as p
from gym_pybullet_drones.control.DSLPIDControl import DSLPIDControl
from gym_pybullet_drones.envs.CtrlAviary import CtrlAviary
from gym_pybullet_drones.utils.enums import DroneModel


def fly(settings: dict) -> dict:
    """Fly the settings' path (``t`` s, ``p`` m, ``v`` m/s) with the camera; timings and tracking."""
    t_ref, p_ref, v_ref = (np.asarray(settings[k], dtype=float) for k in ("t", "p", "v"))
    env = CtrlAviary(drone_model=DroneModel.CF2X, num_drones=1, initial_xyzs=p_ref[:1], gui=False,
                     record=False, obstacles=False, user_debug_gui=False)
    obs, _ = env.reset()  # resets the PyBullet scene: the gates come after it
    for gate in settings["gates"]:
        p.loadURDF(gate["urdf"], gate["pos"], gate["quat"], useFixedBase=True, physicsClientId=env.CLIENT)
    env.IMG_RES = np.array([settings["width"], settings["height"]])
    ctrl = DSLPIDControl(drone_model=DroneModel.CF2X)
    dt = 1.0 / env.CTRL_FREQ
    n = int((t_ref[-1] - t_ref[0]) / dt)
    frame_period, next_frame, frames = 1.0 / settings["camera_hz"], 0.0, 0
    render_s, errors = 0.0, []
    start = time.perf_counter()
    for k in range(n):
        t = k * dt
        target_p = np.array([np.interp(t + t_ref[0], t_ref, p_ref[:, i]) for i in range(3)])
        target_v = np.array([np.interp(t + t_ref[0], t_ref, v_ref[:, i]) for i in range(3)])
        rpm, _, _ = ctrl.computeControlFromState(control_timestep=dt, state=obs[0], target_pos=target_p,
                                                 target_vel=target_v)
        obs, _, _, _, _ = env.step(rpm.reshape(1, 4))
        errors.append(float(np.linalg.norm(obs[0][:3] - target_p)))
        if t + 1e-9 >= next_frame:
            t_frame = time.perf_counter()
            rgb, _, _ = env._getDroneImages(0, segmentation=False)
            render_s += time.perf_counter() - t_frame
            frames += 1
            next_frame += frame_period
            assert rgb.shape == (settings["height"], settings["width"], 4)
    wall = time.perf_counter() - start
    env.close()
    return {"sim_s": n * dt, "wall_s": wall, "realtime_factor": n * dt / wall, "frames": frames,
            "render_s": render_s, "frames_per_s_rendering": frames / render_s if render_s else None,
            "pyb_freq_hz": env.PYB_FREQ, "ctrl_freq_hz": env.CTRL_FREQ,
            "mean_tracking_error_m": float(np.mean(errors)), "max_tracking_error_m": float(np.max(errors)),
            "gym_pybullet_drones": metadata.version("gym-pybullet-drones"),
            "pybullet_build": p.getAPIVersion()}


if __name__ == "__main__":
    with open(sys.argv[1]) as fh:
        print(json.dumps(fly(json.load(fh))))
