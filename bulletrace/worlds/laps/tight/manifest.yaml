generator: bulletrace.trajectory
generator_version: '1'
track: tight
track_file: worlds/tight.yaml
track_sha256: 3e2f92d803b26ad38607794385ce43d4d6ae9cd64237e70eb20b5f97b21e4bea
seed: 0
splits: {train: 4, test: 4}
lap_time_definition: t(cross last gate) - t(cross gate 0), s; the reference also has a lead-in before
  gate 0 and a lead-out after the last gate
columns: [t, px, py, pz, qw, qx, qy, qz, vx, vy, vz, ax, ay, az, wx, wy, wz, c]
rate_hz: 100.0
float_format: '%.9g'
params:
  lead_in: 3.0
  lead_out: 3.0
  offset_max: 0.4
  dir_yaw_sigma_deg: 4.0
  dir_pitch_sigma_deg: 2.0
  time_sigma: 0.06
  line_lateral_sigma: 0.03
  line_vertical_sigma: 0.01
  via_min_length: 8.0
  max_crossing_yaw_deg: 12.0
  max_crossing_pitch_deg: 6.0
  plan_max_iter: 100
  rate_hz: 100.0
  check_rate_hz: 500.0
  skill_scales: [1.0, 0.8, 0.6, 0.45, 0.3, 0.2, 0.1, 0.05, 0.0]
limits: {thrust_max: 19.53, thrust_min: 1.0, rate_max: 5.4, rate_norm_max: 5.4, clearance: 0.3, arena_margin: 1.0,
  z_min: 0.5, min_horizontal_speed: 2.0}
nominal_plan:
  track_name: tight
  gate_offsets:
  - [-0.23752670046997676, -0.4999999999999999]
  - [0.28398867083344137, 0.48954959663076225]
  - [0.4999999999999999, 0.1389581565202827]
  - [0.4999999999999999, -0.39523958246607205]
  - [0.4999999999999999, -0.4999999999999999]
  - [-0.2499999999999999, 0.2499999999999999]
  - [-0.2776503173593399, -0.4999999999999999]
  gate_dirs:
  - [-0.07291103302673807, 0.07611413021744977]
  - [0.20943951023931956, 0.0971801392719137]
  - [-0.20943951023931956, -0.011137745897455502]
  - [-0.11101822563224002, -0.10471975511965978]
  - [-0.16024737339901773, -0.1019670314944282]
  - [0.1386569830409596, 0.04113811626699534]
  - [0.20943951023931956, -0.0417464116989415]
  via_segments: [1, 2, 3, 4, 5, 6]
  via_base:
  - [-4.193375664161701, -7.957129117855182, 2.336717018231203]
  - [10.077637664462001, -7.10867795920402, 3.001886726276315]
  - [13.860221063575436, 5.064369425848059, 3.5696222753797118]
  - [4.342728736044703, 6.5145100375815215, 3.125644441764726]
  - [-2.654955189396294, 0.8010273475977281, 2.1667566148201067]
  - [-13.618139290686885, 0.44950454834457326, 2.129204972335728]
  via_normal:
  - [-0.009084061139835458, 0.9999587390653715, 0.0]
  - [-0.41725376129459407, 0.9087900190283309, 0.0]
  - [-0.9391202916293249, -0.343588529858102, 0.0]
  - [0.3715846471799264, -0.9283990790496129, 0.0]
  - [0.6799350205214311, -0.7332723694975294, 0.0]
  - [-0.5879755999808604, -0.8088786644652877, 0.0]
  via_offsets:
  - [-0.6025878054083048, -0.17740379454884295]
  - [1.434649085950444, 0.48527619617876316]
  - [0.069648020927217, 0.23123863788771878]
  - [0.32979177773034385, -0.428625370312577]
  - [-0.6107756597726978, -0.44062798584849905]
  - [-0.5894492774751318, -0.02564435666087492]
  durations: [0.020639935097690753, 0.055929341190985894, 0.06870256883004704, 0.06207197787796605, 0.07877811116986135,
    0.1191480902010539, 0.08809883442021056, 0.08152308559946633, 0.05398792867000309, 0.04833801355569446,
    0.0762060116311354, 0.10222099156903194, 0.06436995345534403, 0.07998515673150929]
  fastest_lap_time: 5.474
laps:
- file: train_00.csv
  sha256: e2bb6942b6393d0ac5d6a07f584a0295224179489787660b48ed9a03277544fd
  split: train
  index: 0
  seed: 2968811710
  target_lap_time: 6.416
  lap_time: 6.416
  target_feasible: true
  skill_scale: 0.1
  duration: 7.133737
  gate_times: [0.147655, 1.036158, 2.040858, 3.523818, 4.490954, 5.377973, 6.563655]
  feasibility:
    thrust_max: 14.9983
    thrust_min: 9.6937
    rate_max: [4.9251, 2.0849, 1.7617]
    rate_norm_max: 5.1879
    speed_max: 20.3358
    min_horizontal_speed: 4.5438
    gates_passed: 7
    min_gate_margin: 0.7112
    max_crossing_angle_deg: 13.4895
    min_frame_clearance: 0.7055
    min_arena_margin: 3.1941
    z_min: 1.2955
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_01.csv
  sha256: 5b99b544df0eacf6a483a15eb53e1d3cd14bd7ef1ecca72e6ed481f4b52010b8
  split: train
  index: 1
  seed: 3831201730
  target_lap_time: 6.394
  lap_time: 6.394
  target_feasible: true
  skill_scale: 0.3
  duration: 7.104168
  gate_times: [0.148098, 1.023542, 2.039882, 3.503708, 4.46682, 5.361242, 6.542098]
  feasibility:
    thrust_max: 17.3185
    thrust_min: 9.7233
    rate_max: [3.8784, 2.3918, 2.6638]
    rate_norm_max: 4.2416
    speed_max: 20.2685
    min_horizontal_speed: 4.7732
    gates_passed: 7
    min_gate_margin: 0.6852
    max_crossing_angle_deg: 13.5684
    min_frame_clearance: 0.6659
    min_arena_margin: 3.2159
    z_min: 1.2459
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_02.csv
  sha256: 26ad18ed96dd02f4180a546abe7f4c907caba424f1a04ddb2bb0177ee0743c56
  split: train
  index: 2
  seed: 2926792190
  target_lap_time: 5.912
  lap_time: 5.912
  target_feasible: true
  skill_scale: 0.2
  duration: 6.580368
  gate_times: [0.13759, 0.95072, 1.868454, 3.236363, 4.136851, 4.957956, 6.04959]
  feasibility:
    thrust_max: 18.7576
    thrust_min: 9.8012
    rate_max: [4.3858, 2.8979, 2.338]
    rate_norm_max: 5.0343
    speed_max: 21.8516
    min_horizontal_speed: 4.9492
    gates_passed: 7
    min_gate_margin: 0.6891
    max_crossing_angle_deg: 14.0263
    min_frame_clearance: 0.6838
    min_arena_margin: 3.1955
    z_min: 1.3614
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_03.csv
  sha256: 8bcf2df71c22d5545d49ebfdbdaa3a313a73f7f6564c7416106660be0114a359
  split: train
  index: 3
  seed: 198478470
  target_lap_time: 7.923
  lap_time: 7.923
  target_feasible: true
  skill_scale: 0.3
  duration: 8.78123
  gate_times: [0.178524, 1.308388, 2.544954, 4.348461, 5.542282, 6.626244, 8.101524]
  feasibility:
    thrust_max: 13.7593
    thrust_min: 9.7593
    rate_max: [3.9234, 2.4606, 2.1294]
    rate_norm_max: 4.7373
    speed_max: 16.8624
    min_horizontal_speed: 3.8469
    gates_passed: 7
    min_gate_margin: 0.665
    max_crossing_angle_deg: 13.6631
    min_frame_clearance: 0.6238
    min_arena_margin: 3.2373
    z_min: 1.3012
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_00.csv
  sha256: 6b858d937a954479f18f604722576e68a6e7c38e12b512d125e54e81f2ea7939
  split: test
  index: 0
  seed: 3964924996
  target_lap_time: 6.493
  lap_time: 6.493
  target_feasible: true
  skill_scale: 0.1
  duration: 7.22334
  gate_times: [0.149874, 1.043225, 2.063416, 3.557666, 4.534055, 5.434529, 6.642874]
  feasibility:
    thrust_max: 15.1229
    thrust_min: 9.794
    rate_max: [4.0244, 2.0653, 1.267]
    rate_norm_max: 4.1448
    speed_max: 20.0195
    min_horizontal_speed: 4.4915
    gates_passed: 7
    min_gate_margin: 0.7148
    max_crossing_angle_deg: 12.7241
    min_frame_clearance: 0.6741
    min_arena_margin: 3.1867
    z_min: 1.2547
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_01.csv
  sha256: 5a712a698fb06a393b039b6a93b1e3e3515f8a302317031e3a6e6a21a65ad397
  split: test
  index: 1
  seed: 901243215
  target_lap_time: 6.471
  lap_time: 6.471
  target_feasible: true
  skill_scale: 0.2
  duration: 7.19166
  gate_times: [0.146928, 1.045281, 2.063357, 3.533503, 4.513578, 5.412234, 6.617928]
  feasibility:
    thrust_max: 17.0709
    thrust_min: 9.7448
    rate_max: [4.1802, 2.6768, 1.7339]
    rate_norm_max: 4.7446
    speed_max: 20.4619
    min_horizontal_speed: 4.6118
    gates_passed: 7
    min_gate_margin: 0.683
    max_crossing_angle_deg: 13.4783
    min_frame_clearance: 0.662
    min_arena_margin: 3.1954
    z_min: 1.2204
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_02.csv
  sha256: e0920fcdb491e5cd2baf4fdc911c5edc1992ccc5b5641c33baa6b15e76610b4c
  split: test
  index: 2
  seed: 3884055042
  target_lap_time: 8.169
  lap_time: 8.169
  target_feasible: true
  skill_scale: 0.8
  duration: 9.029146
  gate_times: [0.19006, 1.352525, 2.668003, 4.551126, 5.706278, 6.873716, 8.35906]
  feasibility:
    thrust_max: 16.791
    thrust_min: 7.0487
    rate_max: [3.7972, 2.1622, 2.2346]
    rate_norm_max: 4.4741
    speed_max: 15.8056
    min_horizontal_speed: 4.1825
    gates_passed: 7
    min_gate_margin: 0.5051
    max_crossing_angle_deg: 18.444
    min_frame_clearance: 0.4998
    min_arena_margin: 3.2323
    z_min: 1.5997
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_03.csv
  sha256: ef0af0faf1db80ca236f4d1fd947e10a949182172ae2434eed1508d096faec7d
  split: test
  index: 3
  seed: 1680122868
  target_lap_time: 6.054
  lap_time: 6.054
  target_feasible: true
  skill_scale: 0.3
  duration: 6.75393
  gate_times: [0.139931, 0.986772, 1.929181, 3.335454, 4.256168, 5.090392, 6.193931]
  feasibility:
    thrust_max: 18.4614
    thrust_min: 9.7518
    rate_max: [4.1521, 3.8334, 2.609]
    rate_norm_max: 4.9146
    speed_max: 21.4728
    min_horizontal_speed: 4.5086
    gates_passed: 7
    min_gate_margin: 0.6301
    max_crossing_angle_deg: 11.9594
    min_frame_clearance: 0.618
    min_arena_margin: 3.1505
    z_min: 1.1656
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
