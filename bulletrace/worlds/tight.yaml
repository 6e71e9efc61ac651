# A tight, three-dimensional track for testing generalisation (not from the paper).
# Format: see bulletrace/sim/track.py. Yaw = direction of flight through the gate.
# Seven gates: a climbing left turn over a high hairpin (4 m), a descending S-bend
# through a low, small gate (2.0 m opening at 1.5 m) and a right turn to finish.
name: tight
gates:
  - {position: [-12.0, -8.0, 2.0], yaw_deg: 0}
  - {position: [4.0, -8.0, 2.5], yaw_deg: 0}
  - {position: [14.0, -2.0, 3.5], yaw_deg: 75}
  - {position: [10.0, 8.0, 4.0], yaw_deg: 180}
  - {position: [0.0, 4.0, 2.5], yaw_deg: 225}
  - {position: [-8.0, -1.0, 1.5], yaw_deg: 180, size: 2.0}
  - {position: [-15.0, 4.0, 2.5], yaw_deg: 90}
frame_width: 0.2
arena:
  x: [-20, 20]
  y: [-12, 12]
  z: [0, 7]
start:
  position: [-16.0, -8.0, 0.6]
  yaw_deg: 0
scenery:
  seed: 1
  props: 16
  walls: true
