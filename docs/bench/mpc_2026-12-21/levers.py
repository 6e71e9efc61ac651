# Ad hoc record (2026-12-21): each MPC lever alone, solves replayed along the same states.
# From the repository root: `git worktree add /tmp/old e6b924a`, `python docs/bench/mpc_2026-12-21/mkseq.py`,
# then for r in 1..5, for v in before lin_only no_riccati no_grid all:
#   OMP_NUM_THREADS=1 taskset -c 0 python docs/bench/mpc_2026-12-21/levers.py $v 2 >> levers.jsonl
import sys, time, numpy as np, importlib, subprocess, json
variant = sys.argv[1]
root = "/tmp/old" if variant == "before" else "/work/main"
sys.path.insert(0, root)
import bulletrace; assert bulletrace.__file__.startswith(root)
from bulletrace.control.mpc import MPCExpert
from bulletrace.sim.track import load_track
from bulletrace.trajectory import lap_dir, load_lap
lap = load_lap(lap_dir("flat")/"train_00.csv", load_track("flat"))
seq = np.load("docs/bench/mpc_2026-12-21/seq_lap.npy")
meds = []
for r in range(int(sys.argv[2])):
    ex = MPCExpert()
    if variant in ("no_riccati", "lin_only"):
        ex._qp._riccati = None
    if variant in ("no_grid", "lin_only"):
        tau = np.arange(2 * ex.config.steps + 1) * 0.5 * ex.config.dt
        from bulletrace.control.mpc.reference_grid import _rows
        ex._grid.window = lambda t, ref: (lambda rows: (rows[0::2, :10], rows[1::2, 10:]))(_rows(ref.sample(t + tau)))
    ts = []
    for row in seq:
        t0 = time.perf_counter(); ex.solve(float(row[0]), row[1:], lap); ts.append(time.perf_counter() - t0)
    meds.append(np.median(ts[5:]) * 1e3)
print(json.dumps({"variant": variant, "medians_ms": meds}))
