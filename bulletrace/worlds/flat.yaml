# The flat figure-eight of Pfeiffer et al. 2022 (gate poses from the authors' track file).
# Format: see bulletrace/sim/track.py. Yaw = direction of flight through the gate.
name: flat
gates:
  - {position: [-1.3, 1.3, 2.1], yaw_deg: 135}
  - {position: [-18.0, 10.0, 2.1], yaw_deg: -135}
  - {position: [-25.0, 0.0, 2.1], yaw_deg: -90}
  - {position: [-18.0, -10.0, 2.1], yaw_deg: -45}
  - {position: [-1.3, -1.3, 2.1], yaw_deg: 45}
  - {position: [1.3, 1.3, 2.1], yaw_deg: 45}
  - {position: [18.0, 10.0, 2.1], yaw_deg: -45}
  - {position: [25.0, 0.0, 2.1], yaw_deg: -90}
  - {position: [18.0, -10.0, 2.1], yaw_deg: -135}
  - {position: [1.3, -1.3, 2.1], yaw_deg: 135}
frame_width: 0.2
arena:
  x: [-30, 30]
  y: [-15, 15]
  z: [0, 8]
start:
  position: [5.0, -4.0, 0.6]
  yaw_deg: 45
scenery:
  seed: 0
  props: 24
  walls: true
