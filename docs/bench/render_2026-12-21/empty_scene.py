"""20 frames of getCameraImage (TinyRenderer, 400×300) in a PyBullet scene with no bodies, for a
profiler (ad hoc, 2026-12-21; docs/bench.md, "Where a lap's 400×300 frame goes"):

    valgrind --tool=callgrind --callgrind-out-file=cg.out python docs/bench/render_2026-12-21/empty_scene.py
    callgrind_annotate cg.out | head -40 > docs/bench/render_2026-12-21/callgrind_empty_scene.txt
"""

import pybullet as pb

client = pb.connect(pb.DIRECT)
view = pb.computeViewMatrix([0, 0, 1], [1, 0, 1], [0, 0, 1], physicsClientId=client)
proj = pb.computeProjectionMatrixFOV(60, 4 / 3, 0.05, 100, physicsClientId=client)
for _ in range(20):
    pb.getCameraImage(400, 300, view, proj, renderer=pb.ER_TINY_RENDERER, flags=pb.ER_NO_SEGMENTATION_MASK,
                      shadow=0, physicsClientId=client)
