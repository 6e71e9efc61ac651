# My own 6-gate track: an oval with a climb on the far side and one smaller gate (1.8 m).
name: oval6
gates:
  - {position: [-5.0, -6.0, 2.5], yaw_deg: 0}
  - {position: [8.0, -6.0, 2.5], yaw_deg: 0}
  - {position: [14.0, 2.0, 3.0], yaw_deg: 90}
  - {position: [4.0, 7.0, 2.5], yaw_deg: 180, size: 1.8}
  - {position: [-8.0, 6.0, 2.0], yaw_deg: 180}
  - {position: [-15.0, 0.0, 2.5], yaw_deg: -90}
frame_width: 0.2
arena:
  x: [-20, 20]
  y: [-12, 12]
  z: [0, 7]
start:
  position: [-14.0, -6.0, 0.6]
  yaw_deg: 0
scenery:
  seed: 3
  props: 12
  walls: true
