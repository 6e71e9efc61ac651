generator: bulletrace.trajectory
generator_version: '1'
track: flat
track_file: worlds/flat.yaml
track_sha256: 07daba8b444b7ced257527301b65ae2a6f112309932234f33ffd0096d0ada0a4
seed: 0
splits: {train: 18, test: 18}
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
  track_name: flat
  gate_offsets:
  - [-0.13474205945030907, -0.15517937679210267]
  - [0.24192874231288417, 0.02407122178460111]
  - [0.4999999999999999, 0.15241504981380163]
  - [0.22601703094305173, 0.00655889503155368]
  - [-0.2152270346341787, -0.26172092728559415]
  - [0.115083507645162, -0.29028237250406125]
  - [-0.21877206724494092, 0.014412583615038367]
  - [-0.4999999999999999, 0.1486317358949401]
  - [-0.24218217338905923, 0.023184514565984526]
  - [0.13470202112844648, -0.155793703102819]
  gate_dirs:
  - [-0.08122497692358117, 0.043934802278832674]
  - [-0.20943951023931956, -0.10471975511965978]
  - [-0.00872804919514937, 0.001561480503473259]
  - [0.20943951023931956, 0.10471975511965978]
  - [0.08480694160848773, -0.032455672939579024]
  - [0.08695292782577992, 0.01789736690458077]
  - [0.20943951023931956, -0.10471975511965978]
  - [-0.01014858605143896, 0.0018065435191083803]
  - [-0.20943951023931956, 0.10471975511965978]
  - [-0.08287906519828761, -0.04470477642681906]
  via_segments: [1, 2, 3, 4, 6, 7, 8, 9]
  via_base:
  - [-9.815819752501831, 9.491103440870257, 2.1]
  - [-22.53697176690826, 4.540630086578304, 2.1]
  - [-22.539641703203152, -4.550554189978417, 2.1]
  - [-9.882525823063784, -9.556810542044992, 2.1]
  - [9.882525823226562, 9.55681054219416, 2.1]
  - [22.53964170320707, 4.550554189998665, 2.1]
  - [22.536971766904415, -4.540630086563329, 2.1]
  - [9.815819752375491, -9.491103440753667, 2.1]
  via_normal:
  - [-0.6239761126157878, -0.7814434150243316, 0.0]
  - [0.783599807679337, -0.6212659184317985, 0.0]
  - [0.7840337024606009, 0.6207182560598021, 0.0]
  - [-0.623334034415411, 0.7819556774775711, 0.0]
  - [-0.6233340344130666, 0.78195567747944, 0.0]
  - [0.7840337024612691, 0.6207182560589579, 0.0]
  - [0.7835998076785552, -0.6212659184327843, 0.0]
  - [-0.6239761126173344, -0.7814434150230967, 0.0]
  via_offsets:
  - [0.05670887747277572, 0.16749759269797843]
  - [-0.43224515903796235, -0.10560374717972398]
  - [-0.44435484869241737, -0.12371735577573155]
  - [0.11938891844462493, 0.2671961793036324]
  - [-0.12534439758138285, 0.21223456307338978]
  - [0.44835634687327175, -0.12066103381842075]
  - [0.43232209895930224, -0.10527576416755546]
  - [-0.05731161798073046, 0.16871502997926582]
  durations: [0.014345079377285797, 0.06727775808973102, 0.07520751160591328, 0.05482969356397902, 0.041548082051975056,
    0.04260499455962583, 0.05514564970289329, 0.07544065826914377, 0.06516690033654236, 0.01676569303028724,
    0.06569114012223111, 0.07520836537609722, 0.05491954997945073, 0.04272782426950808, 0.04158903332609904,
    0.054857020582683505, 0.07506433875719445, 0.06728311802838277, 0.01432758897097633]
  fastest_lap_time: 10.019
laps:
- file: train_00.csv
  sha256: 35ccc953ff5d3501c3fc78f5d0f364ae66bba59171015cd833cb66b9fb6fe326
  split: train
  index: 0
  seed: 2968811710
  target_lap_time: 12.1
  lap_time: 12.1
  target_feasible: true
  skill_scale: 0.45
  duration: 12.451293
  gate_times: [0.172925, 1.987993, 3.215214, 4.413701, 6.14933, 6.360985, 8.103014, 9.320556, 10.515094,
    12.272925]
  feasibility:
    thrust_max: 19.1273
    thrust_min: 9.7861
    rate_max: [3.2738, 3.1985, 2.5602]
    rate_norm_max: 4.4618
    speed_max: 17.5143
    min_horizontal_speed: 7.0003
    gates_passed: 10
    min_gate_margin: 0.755
    max_crossing_angle_deg: 14.1699
    min_frame_clearance: 0.7452
    min_arena_margin: 3.9282
    z_min: 1.7705
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_01.csv
  sha256: 7de9c4e3d1a00a81081e1373b6e39b1cb303488395857020db4c2fcc40b69a63
  split: train
  index: 1
  seed: 3831201730
  target_lap_time: 12.4
  lap_time: 12.4
  target_feasible: true
  skill_scale: 0.45
  duration: 12.773476
  gate_times: [0.18767, 1.965594, 3.163948, 4.436073, 6.245754, 6.466399, 8.282838, 9.504352, 10.760988,
    12.58767]
  feasibility:
    thrust_max: 18.2912
    thrust_min: 9.7934
    rate_max: [2.7893, 2.9323, 2.1344]
    rate_norm_max: 3.3324
    speed_max: 16.7916
    min_horizontal_speed: 6.659
    gates_passed: 10
    min_gate_margin: 0.8603
    max_crossing_angle_deg: 16.8339
    min_frame_clearance: 0.8559
    min_arena_margin: 4.0458
    z_min: 1.7838
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_02.csv
  sha256: 4cf7372b232bad951fd8534415f87f8fafdcdc46f1750a9b12505ba91ee97dfb
  split: train
  index: 2
  seed: 2926792190
  target_lap_time: 11.55
  lap_time: 11.55
  target_feasible: true
  skill_scale: 0.45
  duration: 11.896152
  gate_times: [0.172527, 1.901162, 3.068849, 4.239476, 5.888666, 6.086349, 7.760874, 8.914882, 10.06947,
    11.722527]
  feasibility:
    thrust_max: 19.1228
    thrust_min: 9.2686
    rate_max: [3.1358, 2.5783, 1.8944]
    rate_norm_max: 3.9353
    speed_max: 18.734
    min_horizontal_speed: 8.1585
    gates_passed: 10
    min_gate_margin: 0.6889
    max_crossing_angle_deg: 15.1719
    min_frame_clearance: 0.6877
    min_arena_margin: 3.8766
    z_min: 1.815
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_03.csv
  sha256: a8cd7b42ff014b97eb835ae816ff34adc72975ee7c50e6bf9df16eac4e7681d9
  split: train
  index: 3
  seed: 198478470
  target_lap_time: 11.75
  lap_time: 11.75
  target_feasible: true
  skill_scale: 0.3
  duration: 12.098785
  gate_times: [0.175881, 1.888127, 3.046129, 4.222095, 5.899575, 6.104144, 7.783584, 8.975877, 10.152872,
    11.925881]
  feasibility:
    thrust_max: 17.9346
    thrust_min: 9.533
    rate_max: [3.8719, 2.6505, 1.8142]
    rate_norm_max: 4.4102
    speed_max: 18.1067
    min_horizontal_speed: 7.6154
    gates_passed: 10
    min_gate_margin: 0.665
    max_crossing_angle_deg: 13.9352
    min_frame_clearance: 0.663
    min_arena_margin: 4.0231
    z_min: 1.7947
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_04.csv
  sha256: 6e65ae9b4302c2760766f8c35c27942208d2229ac5f1b5ac38f97a0ae5d192da
  split: train
  index: 4
  seed: 53917133
  target_lap_time: 11.62
  lap_time: 11.62
  target_feasible: true
  skill_scale: 0.6
  duration: 11.961197
  gate_times: [0.182268, 1.879228, 3.011624, 4.178105, 5.929299, 6.129281, 7.86481, 9.009055, 10.104516,
    11.802268]
  feasibility:
    thrust_max: 19.1621
    thrust_min: 9.2927
    rate_max: [3.4757, 3.6908, 2.7435]
    rate_norm_max: 4.2049
    speed_max: 18.9368
    min_horizontal_speed: 7.3271
    gates_passed: 10
    min_gate_margin: 0.5645
    max_crossing_angle_deg: 12.407
    min_frame_clearance: 0.5548
    min_arena_margin: 3.725
    z_min: 1.7359
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_05.csv
  sha256: 830e9c4d3d4a8f43b9e437823274058881315a2565791feb6d396cb99223134f
  split: train
  index: 5
  seed: 1387925762
  target_lap_time: 11.45
  lap_time: 11.45
  target_feasible: true
  skill_scale: 0.3
  duration: 11.789522
  gate_times: [0.172294, 1.821348, 2.942645, 4.107724, 5.789721, 5.987094, 7.645991, 8.820305, 9.946267,
    11.622294]
  feasibility:
    thrust_max: 18.8916
    thrust_min: 9.1756
    rate_max: [2.8624, 3.1241, 2.42]
    rate_norm_max: 3.9525
    speed_max: 18.7977
    min_horizontal_speed: 8.0181
    gates_passed: 10
    min_gate_margin: 0.7549
    max_crossing_angle_deg: 13.3005
    min_frame_clearance: 0.7521
    min_arena_margin: 3.7405
    z_min: 1.6789
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_06.csv
  sha256: 65f2163e63834e17c87329112b567f5921986cfd98091d42226fc4f8e91f8e13
  split: train
  index: 6
  seed: 3226724236
  target_lap_time: 11.66
  lap_time: 11.66
  target_feasible: true
  skill_scale: 0.6
  duration: 12.01421
  gate_times: [0.170993, 1.910854, 3.074053, 4.269379, 5.968196, 6.170787, 7.873378, 9.044514, 10.174474,
    11.830993]
  feasibility:
    thrust_max: 18.8568
    thrust_min: 9.5119
    rate_max: [3.2938, 3.0396, 2.3427]
    rate_norm_max: 4.1751
    speed_max: 18.3138
    min_horizontal_speed: 7.5686
    gates_passed: 10
    min_gate_margin: 0.7551
    max_crossing_angle_deg: 15.9355
    min_frame_clearance: 0.7533
    min_arena_margin: 3.7675
    z_min: 1.5935
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_07.csv
  sha256: df9f5c18cb7d12cfedf9e87dd7370e502910fc72ad6c3d9574e5bb3e5c6b39c6
  split: train
  index: 7
  seed: 3185474749
  target_lap_time: 11.33
  lap_time: 11.33
  target_feasible: true
  skill_scale: 0.3
  duration: 11.66594
  gate_times: [0.166438, 1.836522, 2.972856, 4.127428, 5.759904, 5.954936, 7.560591, 8.720372, 9.842637,
    11.496438]
  feasibility:
    thrust_max: 18.1884
    thrust_min: 9.7833
    rate_max: [2.7641, 2.6932, 1.867]
    rate_norm_max: 3.4567
    speed_max: 18.9923
    min_horizontal_speed: 8.3713
    gates_passed: 10
    min_gate_margin: 0.817
    max_crossing_angle_deg: 13.9188
    min_frame_clearance: 0.8122
    min_arena_margin: 3.9269
    z_min: 1.6724
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_08.csv
  sha256: c01f32d67a84921e9fce0be459db7af3fa647791b3512505a0ecccba6351b612
  split: train
  index: 8
  seed: 2012181747
  target_lap_time: 11.18
  lap_time: 11.18
  target_feasible: true
  skill_scale: 0.3
  duration: 11.509861
  gate_times: [0.164218, 1.818997, 2.903422, 4.029942, 5.642193, 5.833698, 7.485795, 8.602162, 9.707555,
    11.344218]
  feasibility:
    thrust_max: 18.2606
    thrust_min: 9.7808
    rate_max: [2.9358, 2.9114, 2.0135]
    rate_norm_max: 3.931
    speed_max: 19.338
    min_horizontal_speed: 7.9631
    gates_passed: 10
    min_gate_margin: 0.6494
    max_crossing_angle_deg: 14.7128
    min_frame_clearance: 0.6461
    min_arena_margin: 3.9856
    z_min: 1.639
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_09.csv
  sha256: bbd1df3bf566de62c97fcfe164e385132abb361b64fa6b42c94083baaa0f4b72
  split: train
  index: 9
  seed: 2790678941
  target_lap_time: 11.0
  lap_time: 11.0
  target_feasible: true
  skill_scale: 0.3
  duration: 11.326541
  gate_times: [0.165273, 1.788099, 2.874076, 3.961253, 5.56946, 5.76325, 7.358327, 8.459541, 9.572507,
    11.165273]
  feasibility:
    thrust_max: 18.9386
    thrust_min: 9.7863
    rate_max: [2.8754, 2.6685, 2.1331]
    rate_norm_max: 3.9533
    speed_max: 19.1056
    min_horizontal_speed: 8.5415
    gates_passed: 10
    min_gate_margin: 0.7365
    max_crossing_angle_deg: 14.8738
    min_frame_clearance: 0.7349
    min_arena_margin: 3.8593
    z_min: 1.6517
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_10.csv
  sha256: 807a1b38edb50d26e0dfc15ec45e4eb2e94a70dab5e7f8de6f91d0a5664879ca
  split: train
  index: 10
  seed: 1754190249
  target_lap_time: 12.78
  lap_time: 12.78
  target_feasible: true
  skill_scale: 0.8
  duration: 13.183107
  gate_times: [0.201082, 2.067113, 3.397161, 4.683168, 6.454896, 6.685023, 8.52004, 9.837361, 11.189655,
    12.981082]
  feasibility:
    thrust_max: 18.3366
    thrust_min: 8.5006
    rate_max: [3.4351, 2.7492, 1.885]
    rate_norm_max: 3.6896
    speed_max: 16.1799
    min_horizontal_speed: 7.3868
    gates_passed: 10
    min_gate_margin: 0.5876
    max_crossing_angle_deg: 18.9711
    min_frame_clearance: 0.5687
    min_arena_margin: 3.6366
    z_min: 1.7641
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_11.csv
  sha256: 4b357e645f07cba930b9519b7a79ca84d905e3e3a33a97a6525ecdba12e6da57
  split: train
  index: 11
  seed: 3269583209
  target_lap_time: 13.82
  lap_time: 13.82
  target_feasible: true
  skill_scale: 1.0
  duration: 14.24068
  gate_times: [0.19965, 2.317481, 3.714219, 5.115307, 7.047238, 7.277726, 9.379891, 10.687385, 11.987505,
    14.01965]
  feasibility:
    thrust_max: 17.6291
    thrust_min: 6.6312
    rate_max: [3.2165, 2.9317, 3.5185]
    rate_norm_max: 4.6279
    speed_max: 16.1916
    min_horizontal_speed: 6.2161
    gates_passed: 10
    min_gate_margin: 0.6272
    max_crossing_angle_deg: 17.3294
    min_frame_clearance: 0.5849
    min_arena_margin: 3.5595
    z_min: 1.626
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_12.csv
  sha256: c00859703c1f79d129fc7a13fde95a28e7961d71bd7faac20b338f3e984c93a0
  split: train
  index: 12
  seed: 163117957
  target_lap_time: 11.71
  lap_time: 11.71
  target_feasible: true
  skill_scale: 0.45
  duration: 12.057484
  gate_times: [0.179305, 1.90181, 3.077468, 4.250012, 5.95795, 6.149523, 7.824191, 8.998081, 10.161712,
    11.889305]
  feasibility:
    thrust_max: 18.5386
    thrust_min: 8.0953
    rate_max: [2.3526, 3.5354, 2.1951]
    rate_norm_max: 3.8484
    speed_max: 19.3519
    min_horizontal_speed: 7.6979
    gates_passed: 10
    min_gate_margin: 0.5865
    max_crossing_angle_deg: 16.8017
    min_frame_clearance: 0.5804
    min_arena_margin: 3.8997
    z_min: 1.7392
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_13.csv
  sha256: dc451dc2e53223146db8aa51c510c15486aa0eb7222f4a3ad87e1ada6af63c50
  split: train
  index: 13
  seed: 1684409658
  target_lap_time: 10.79
  lap_time: 10.79
  target_feasible: true
  skill_scale: 0.3
  duration: 11.103219
  gate_times: [0.156911, 1.738225, 2.821458, 3.88587, 5.465145, 5.649798, 7.202953, 8.300612, 9.379838,
    10.946911]
  feasibility:
    thrust_max: 18.9958
    thrust_min: 9.7876
    rate_max: [2.8979, 3.2534, 2.5516]
    rate_norm_max: 4.3872
    speed_max: 20.0582
    min_horizontal_speed: 8.9518
    gates_passed: 10
    min_gate_margin: 0.6317
    max_crossing_angle_deg: 14.639
    min_frame_clearance: 0.6308
    min_arena_margin: 3.8191
    z_min: 1.7868
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_14.csv
  sha256: 6d5845ed0da399f5f578671a642625d85e221f4c0b9385a52ee15190104c1056
  split: train
  index: 14
  seed: 2911527299
  target_lap_time: 14.46
  lap_time: 14.46
  target_feasible: true
  skill_scale: 1.0
  duration: 14.911964
  gate_times: [0.231665, 2.296088, 3.715243, 5.142569, 7.280725, 7.523398, 9.595757, 11.059185, 12.58973,
    14.691665]
  feasibility:
    thrust_max: 16.9242
    thrust_min: 8.7155
    rate_max: [2.966, 2.7475, 1.9827]
    rate_norm_max: 3.7197
    speed_max: 15.2835
    min_horizontal_speed: 5.6626
    gates_passed: 10
    min_gate_margin: 0.6708
    max_crossing_angle_deg: 17.5987
    min_frame_clearance: 0.6668
    min_arena_margin: 3.5446
    z_min: 1.5441
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_15.csv
  sha256: 486ba4e03e7158085fbd7a0b127c019a741e0a60f344cbd5ffa7b2d0cebfd601
  split: train
  index: 15
  seed: 817502473
  target_lap_time: 11.67
  lap_time: 11.67
  target_feasible: true
  skill_scale: 0.45
  duration: 12.016562
  gate_times: [0.176768, 1.926032, 3.093905, 4.251849, 5.959834, 6.162576, 7.816145, 8.981996, 10.13048,
    11.846768]
  feasibility:
    thrust_max: 19.2648
    thrust_min: 9.777
    rate_max: [2.4393, 2.9078, 2.194]
    rate_norm_max: 3.4628
    speed_max: 18.2946
    min_horizontal_speed: 7.9237
    gates_passed: 10
    min_gate_margin: 0.705
    max_crossing_angle_deg: 15.6533
    min_frame_clearance: 0.6978
    min_arena_margin: 3.7661
    z_min: 1.7779
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_16.csv
  sha256: d4f5791bcae360649bd35106b0b5d02579f219d037dedbfcf058eb690dbefb2e
  split: train
  index: 16
  seed: 3207880346
  target_lap_time: 13.26
  lap_time: 13.26
  target_feasible: true
  skill_scale: 0.8
  duration: 13.643214
  gate_times: [0.188123, 2.026489, 3.292999, 4.689724, 6.537714, 6.779048, 8.797159, 10.089397, 11.446095,
    13.448123]
  feasibility:
    thrust_max: 18.6882
    thrust_min: 7.3937
    rate_max: [4.496, 3.7049, 2.3131]
    rate_norm_max: 4.9287
    speed_max: 15.9734
    min_horizontal_speed: 6.2566
    gates_passed: 10
    min_gate_margin: 0.5029
    max_crossing_angle_deg: 14.8053
    min_frame_clearance: 0.5018
    min_arena_margin: 3.4716
    z_min: 1.6568
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: train_17.csv
  sha256: 0d4a66a8af2d887db3af4cf88015e4d1b786f4efeda708533cf330eb4cd13dc4
  split: train
  index: 17
  seed: 3077685671
  target_lap_time: 11.88
  lap_time: 11.88
  target_feasible: true
  skill_scale: 0.45
  duration: 12.229204
  gate_times: [0.175121, 1.897097, 3.08354, 4.292832, 5.998448, 6.189745, 7.879555, 9.096458, 10.294149,
    12.055121]
  feasibility:
    thrust_max: 18.6981
    thrust_min: 9.3037
    rate_max: [2.6299, 3.1529, 2.2628]
    rate_norm_max: 3.7651
    speed_max: 19.3891
    min_horizontal_speed: 7.5236
    gates_passed: 10
    min_gate_margin: 0.7897
    max_crossing_angle_deg: 16.6142
    min_frame_clearance: 0.7851
    min_arena_margin: 4.0515
    z_min: 1.713
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_00.csv
  sha256: 47e8e5affa3415f92f53f7b0fad307be3cbc8e821a260e1823ae306410a38de6
  split: test
  index: 0
  seed: 3964924996
  target_lap_time: 11.38
  lap_time: 11.38
  target_feasible: true
  skill_scale: 0.45
  duration: 11.711439
  gate_times: [0.167146, 1.891165, 2.998955, 4.167651, 5.810158, 6.002661, 7.681464, 8.796272, 9.877148,
    11.547146]
  feasibility:
    thrust_max: 18.6285
    thrust_min: 9.7979
    rate_max: [3.2048, 2.8575, 2.5778]
    rate_norm_max: 4.2452
    speed_max: 19.2482
    min_horizontal_speed: 7.9098
    gates_passed: 10
    min_gate_margin: 0.6008
    max_crossing_angle_deg: 16.5816
    min_frame_clearance: 0.5973
    min_arena_margin: 3.839
    z_min: 1.738
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_01.csv
  sha256: 7323a7bf255f83d122acb5cb1383d35c6a7c1aa38fc7759c3c28812fd4bc71cf
  split: test
  index: 1
  seed: 901243215
  target_lap_time: 11.8
  lap_time: 11.8
  target_feasible: true
  skill_scale: 0.6
  duration: 12.161248
  gate_times: [0.182209, 1.935628, 3.098244, 4.276745, 5.9795, 6.180171, 7.860508, 9.065176, 10.230218,
    11.982209]
  feasibility:
    thrust_max: 18.6023
    thrust_min: 9.7246
    rate_max: [2.2073, 3.2275, 1.5127]
    rate_norm_max: 3.244
    speed_max: 18.4689
    min_horizontal_speed: 7.9142
    gates_passed: 10
    min_gate_margin: 0.6691
    max_crossing_angle_deg: 15.6641
    min_frame_clearance: 0.6682
    min_arena_margin: 3.6455
    z_min: 1.6933
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_02.csv
  sha256: 8ba6ee079526178234917f972697762e53ea28432a1081f817c63d5400291331
  split: test
  index: 2
  seed: 3884055042
  target_lap_time: 11.23
  lap_time: 11.23
  target_feasible: true
  skill_scale: 0.3
  duration: 11.56414
  gate_times: [0.164489, 1.795367, 2.926437, 4.076687, 5.709785, 5.897712, 7.486293, 8.59986, 9.716695,
    11.394489]
  feasibility:
    thrust_max: 18.4629
    thrust_min: 9.4489
    rate_max: [3.2021, 3.1694, 2.3701]
    rate_norm_max: 4.4455
    speed_max: 19.7155
    min_horizontal_speed: 8.7102
    gates_passed: 10
    min_gate_margin: 0.7585
    max_crossing_angle_deg: 14.5407
    min_frame_clearance: 0.7568
    min_arena_margin: 3.9191
    z_min: 1.8348
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_03.csv
  sha256: da2b8da49aa866c9f424397a0fc8eea303b27d2804a6b485ecdc6fb32c974b2c
  split: test
  index: 3
  seed: 1680122868
  target_lap_time: 11.51
  lap_time: 11.51
  target_feasible: true
  skill_scale: 0.45
  duration: 11.845024
  gate_times: [0.169433, 1.903041, 3.023215, 4.190567, 5.849576, 6.054101, 7.720118, 8.883022, 9.99824,
    11.679433]
  feasibility:
    thrust_max: 18.8309
    thrust_min: 9.3868
    rate_max: [2.3482, 3.367, 2.09]
    rate_norm_max: 3.6836
    speed_max: 18.1583
    min_horizontal_speed: 8.3746
    gates_passed: 10
    min_gate_margin: 0.6041
    max_crossing_angle_deg: 13.1289
    min_frame_clearance: 0.601
    min_arena_margin: 3.6614
    z_min: 1.6183
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_04.csv
  sha256: dc4d125614d7f443843e8132da7ca850049cf1344d22f15515b662622b3bcf7c
  split: test
  index: 4
  seed: 1735430462
  target_lap_time: 12.28
  lap_time: 12.28
  target_feasible: true
  skill_scale: 0.3
  duration: 12.637786
  gate_times: [0.18073, 1.988025, 3.194991, 4.450611, 6.231753, 6.442902, 8.239209, 9.456795, 10.687301,
    12.46073]
  feasibility:
    thrust_max: 18.391
    thrust_min: 9.7896
    rate_max: [2.4665, 2.8468, 1.6724]
    rate_norm_max: 3.7311
    speed_max: 17.5652
    min_horizontal_speed: 7.3605
    gates_passed: 10
    min_gate_margin: 0.8239
    max_crossing_angle_deg: 13.7019
    min_frame_clearance: 0.8212
    min_arena_margin: 3.8047
    z_min: 1.6984
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_05.csv
  sha256: e3234a34890fb3c1576c458b85344de8dd80c18c7baba512a724365f8c264570
  split: test
  index: 5
  seed: 3507651262
  target_lap_time: 11.7
  lap_time: 11.7
  target_feasible: true
  skill_scale: 0.45
  duration: 12.053689
  gate_times: [0.178565, 1.911272, 3.07013, 4.198605, 5.93605, 6.139667, 7.870248, 9.034606, 10.223835,
    11.878565]
  feasibility:
    thrust_max: 19.2891
    thrust_min: 8.6089
    rate_max: [2.8885, 2.4029, 1.5551]
    rate_norm_max: 3.1531
    speed_max: 18.1875
    min_horizontal_speed: 8.1089
    gates_passed: 10
    min_gate_margin: 0.6339
    max_crossing_angle_deg: 15.9005
    min_frame_clearance: 0.6263
    min_arena_margin: 3.8244
    z_min: 1.5948
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_06.csv
  sha256: f2fa0742475d1716db6c36384f1c089e8975dbb504fdc2f2ded9f4ad70bbd877
  split: test
  index: 6
  seed: 2628780106
  target_lap_time: 12.62
  lap_time: 12.62
  target_feasible: true
  skill_scale: 0.8
  duration: 12.992827
  gate_times: [0.185688, 1.996742, 3.293447, 4.567815, 6.362527, 6.578951, 8.396386, 9.679344, 10.949628,
    12.805688]
  feasibility:
    thrust_max: 19.4692
    thrust_min: 8.2995
    rate_max: [3.3632, 3.2961, 2.0818]
    rate_norm_max: 3.5503
    speed_max: 17.1267
    min_horizontal_speed: 7.0605
    gates_passed: 10
    min_gate_margin: 0.4318
    max_crossing_angle_deg: 17.4251
    min_frame_clearance: 0.4187
    min_arena_margin: 3.6341
    z_min: 1.6328
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_07.csv
  sha256: be24a346db556243cf3cb6600dd63c37f453abda8d95a77fedc5b998bcef119b
  split: test
  index: 7
  seed: 253989330
  target_lap_time: 13.57
  lap_time: 13.57
  target_feasible: true
  skill_scale: 1.0
  duration: 13.969862
  gate_times: [0.189304, 2.111839, 3.489762, 4.863398, 6.88989, 7.118307, 9.084933, 10.487855, 11.894353,
    13.759304]
  feasibility:
    thrust_max: 18.8726
    thrust_min: 6.1972
    rate_max: [3.1658, 3.0868, 2.0175]
    rate_norm_max: 3.4687
    speed_max: 16.2299
    min_horizontal_speed: 5.8098
    gates_passed: 10
    min_gate_margin: 0.6866
    max_crossing_angle_deg: 20.7366
    min_frame_clearance: 0.642
    min_arena_margin: 3.7344
    z_min: 1.8168
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_08.csv
  sha256: 4a09402d5c746c4d67513984d1756fecd221cd789ceedbbb84d00009b7ddec5e
  split: test
  index: 8
  seed: 1236819798
  target_lap_time: 11.76
  lap_time: 11.76
  target_feasible: true
  skill_scale: 0.8
  duration: 12.111771
  gate_times: [0.181025, 1.828567, 3.014387, 4.157101, 5.941928, 6.146491, 7.916499, 9.050333, 10.255848,
    11.941025]
  feasibility:
    thrust_max: 19.3124
    thrust_min: 9.7762
    rate_max: [3.2136, 3.3466, 3.1696]
    rate_norm_max: 3.9389
    speed_max: 18.16
    min_horizontal_speed: 7.0375
    gates_passed: 10
    min_gate_margin: 0.6281
    max_crossing_angle_deg: 17.4124
    min_frame_clearance: 0.6221
    min_arena_margin: 3.8569
    z_min: 1.611
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_09.csv
  sha256: 07073251d8525048374bce1ce52620e275d4333a899d68aafb8a1064a4d95612
  split: test
  index: 9
  seed: 4206527951
  target_lap_time: 11.81
  lap_time: 11.81
  target_feasible: true
  skill_scale: 0.6
  duration: 12.150586
  gate_times: [0.175684, 1.931644, 3.098718, 4.292968, 6.001423, 6.208209, 7.875643, 9.075869, 10.235827,
    11.985684]
  feasibility:
    thrust_max: 19.3793
    thrust_min: 9.7708
    rate_max: [4.9224, 3.4313, 2.6967]
    rate_norm_max: 5.3556
    speed_max: 18.2524
    min_horizontal_speed: 6.4332
    gates_passed: 10
    min_gate_margin: 0.523
    max_crossing_angle_deg: 16.2972
    min_frame_clearance: 0.5187
    min_arena_margin: 3.9417
    z_min: 1.5711
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_10.csv
  sha256: da4528fda514fbc7d3c9c159e5f4559e994fc2c88514d7848576b7b50720e161
  split: test
  index: 10
  seed: 3374987636
  target_lap_time: 13.05
  lap_time: 13.05
  target_feasible: true
  skill_scale: 0.8
  duration: 13.430122
  gate_times: [0.191757, 2.182476, 3.463105, 4.82272, 6.602028, 6.83269, 8.680364, 10.008522, 11.389567,
    13.241757]
  feasibility:
    thrust_max: 18.2465
    thrust_min: 9.039
    rate_max: [3.2661, 2.5273, 2.2482]
    rate_norm_max: 4.091
    speed_max: 16.3056
    min_horizontal_speed: 6.2863
    gates_passed: 10
    min_gate_margin: 0.4305
    max_crossing_angle_deg: 15.7298
    min_frame_clearance: 0.4286
    min_arena_margin: 3.434
    z_min: 1.5516
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_11.csv
  sha256: 30ffc544c6ffdeb74bd7ba8b565470509a0928d39f34a4597d8fd76b496a0948
  split: test
  index: 11
  seed: 3121772807
  target_lap_time: 14.91
  lap_time: 14.91
  target_feasible: true
  skill_scale: 1.0
  duration: 15.325623
  gate_times: [0.215372, 2.41023, 3.905923, 5.423914, 7.665238, 7.92318, 9.965656, 11.473015, 12.921628,
    15.125372]
  feasibility:
    thrust_max: 16.7821
    thrust_min: 7.5099
    rate_max: [2.381, 2.8308, 1.8185]
    rate_norm_max: 2.8741
    speed_max: 15.0463
    min_horizontal_speed: 4.8766
    gates_passed: 10
    min_gate_margin: 0.5732
    max_crossing_angle_deg: 20.9773
    min_frame_clearance: 0.5714
    min_arena_margin: 3.8478
    z_min: 1.412
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_12.csv
  sha256: 713e0086568596be01fca77934b3aa2e253d818fe8bb1a25cc6fa5ef1991a94c
  split: test
  index: 12
  seed: 2774424488
  target_lap_time: 12.04
  lap_time: 12.04
  target_feasible: true
  skill_scale: 0.45
  duration: 12.399394
  gate_times: [0.182816, 1.956786, 3.188831, 4.380585, 6.149315, 6.350846, 8.068545, 9.282942, 10.443593,
    12.222816]
  feasibility:
    thrust_max: 19.1276
    thrust_min: 9.3063
    rate_max: [2.1753, 2.6757, 2.1473]
    rate_norm_max: 3.1675
    speed_max: 18.3888
    min_horizontal_speed: 7.6505
    gates_passed: 10
    min_gate_margin: 0.6331
    max_crossing_angle_deg: 15.0031
    min_frame_clearance: 0.6307
    min_arena_margin: 4.0089
    z_min: 1.5742
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_13.csv
  sha256: 9764bf11c03c8e833e94715681915db107b126884fd7396052ba018bad6190ef
  split: test
  index: 13
  seed: 2525707706
  target_lap_time: 11.85
  lap_time: 11.85
  target_feasible: true
  skill_scale: 0.6
  duration: 12.206343
  gate_times: [0.173173, 1.948356, 3.127262, 4.286457, 5.940291, 6.144673, 7.919984, 9.090055, 10.283237,
    12.023173]
  feasibility:
    thrust_max: 18.235
    thrust_min: 9.1272
    rate_max: [2.9142, 2.5188, 2.3429]
    rate_norm_max: 3.764
    speed_max: 18.135
    min_horizontal_speed: 8.085
    gates_passed: 10
    min_gate_margin: 0.6764
    max_crossing_angle_deg: 17.7263
    min_frame_clearance: 0.6728
    min_arena_margin: 3.9139
    z_min: 1.6995
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_14.csv
  sha256: a79dd0711ff573753732abd386aedb1058f86528de398209d9001c1372d03278
  split: test
  index: 14
  seed: 3019817973
  target_lap_time: 11.05
  lap_time: 11.05
  target_feasible: true
  skill_scale: 0.3
  duration: 11.380231
  gate_times: [0.161005, 1.775312, 2.878562, 4.025745, 5.612666, 5.798643, 7.433918, 8.51959, 9.617542,
    11.211005]
  feasibility:
    thrust_max: 19.2226
    thrust_min: 9.2217
    rate_max: [2.5216, 3.2708, 2.1575]
    rate_norm_max: 3.8867
    speed_max: 19.9286
    min_horizontal_speed: 8.2143
    gates_passed: 10
    min_gate_margin: 0.7854
    max_crossing_angle_deg: 14.0602
    min_frame_clearance: 0.7827
    min_arena_margin: 3.9534
    z_min: 1.8086
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_15.csv
  sha256: 867cf0bdbfd10833ebfe46aceaf2f20068ffedb71b0c6f1f03746cf728958b2d
  split: test
  index: 15
  seed: 883346416
  target_lap_time: 14.19
  lap_time: 14.19
  target_feasible: true
  skill_scale: 1.0
  duration: 14.608343
  gate_times: [0.208314, 2.266136, 3.720522, 5.088655, 7.214676, 7.454898, 9.551352, 10.96726, 12.313638,
    14.398314]
  feasibility:
    thrust_max: 17.4523
    thrust_min: 8.8694
    rate_max: [3.106, 2.3552, 1.8222]
    rate_norm_max: 3.2316
    speed_max: 15.5509
    min_horizontal_speed: 4.977
    gates_passed: 10
    min_gate_margin: 0.4462
    max_crossing_angle_deg: 15.2552
    min_frame_clearance: 0.4402
    min_arena_margin: 4.051
    z_min: 1.4411
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_16.csv
  sha256: e265b797a3a6906b34be9bbe87084cbaa061d83bc3dd9b8cb48e010db5b267b5
  split: test
  index: 16
  seed: 3142248894
  target_lap_time: 11.9
  lap_time: 11.9
  target_feasible: true
  skill_scale: 0.3
  duration: 12.255598
  gate_times: [0.177546, 1.923543, 3.092114, 4.292066, 5.994302, 6.203994, 7.93399, 9.132733, 10.310095,
    12.077546]
  feasibility:
    thrust_max: 19.2187
    thrust_min: 9.4768
    rate_max: [3.0634, 2.6663, 3.0006]
    rate_norm_max: 4.0411
    speed_max: 17.7358
    min_horizontal_speed: 7.6057
    gates_passed: 10
    min_gate_margin: 0.63
    max_crossing_angle_deg: 14.3332
    min_frame_clearance: 0.6284
    min_arena_margin: 3.9842
    z_min: 1.7618
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
- file: test_17.csv
  sha256: 05c972535ed414d89d79a7d06924bf9c3a59245451e3fbc77d87850264f80e4b
  split: test
  index: 17
  seed: 4138840400
  target_lap_time: 11.62
  lap_time: 11.62
  target_feasible: true
  skill_scale: 0.6
  duration: 11.965722
  gate_times: [0.167098, 1.821897, 2.9517, 4.141488, 5.85933, 6.061917, 7.748346, 8.975755, 10.133219,
    11.787098]
  feasibility:
    thrust_max: 18.4067
    thrust_min: 9.7033
    rate_max: [3.9696, 2.6387, 1.4698]
    rate_norm_max: 4.1267
    speed_max: 18.2869
    min_horizontal_speed: 7.3822
    gates_passed: 10
    min_gate_margin: 0.6032
    max_crossing_angle_deg: 18.0673
    min_frame_clearance: 0.5984
    min_arena_margin: 3.983
    z_min: 1.5734
    dynamics_ok: true
    geometry_ok: true
    violations: []
    ok: true
