# The camera bench (bench_camera at 200x150 and 400x300, 60 frames, one core) on the code before the
# painter change (/tmp/prev = e0ebeb2) and after, alternating, three times; output in the .txt beside it.
for i in 1 2 3; do
for d in /tmp/prev /work/main; do
(cd $d && PYTHONPATH=$d taskset -c 0 python -c "
import json
from bulletrace.apps.bench import bench_camera
r = bench_camera(sizes=((200, 150), (400, 300)), frames=60)
print('$d', json.dumps({k: round(v, 3) for k, v in r.items() if 'room_pybullet' not in k and 'speedup' not in k}))
" 2>/dev/null)
done; done
