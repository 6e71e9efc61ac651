"""The simulated world: the quadrotor (airframe, rate controller, motors), the track and its gates,
the arena, the FPV camera and what it sees, the race's referee, and the on-board sensors and EKF.
Imports only the root modules (config, geometry, files, types); everything else builds on it.
"""
