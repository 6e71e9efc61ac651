# Ad hoc record (2026-12-21): the states a closed-loop MPC flight visits (t, x), for levers.py.
import numpy as np, math
from bulletrace.bench.mpc import simulate_model, sampled_figure_eight, SinusoidReference
from bulletrace.control.mpc import MPCExpert
from bulletrace.sim.track import load_track
from bulletrace.trajectory import lap_dir, load_lap
for which, ref in [("lap", load_lap(lap_dir("flat")/"train_00.csv", load_track("flat"))), ("sampled", sampled_figure_eight()), ("fig8", SinusoidReference.figure_eight(10.0, 0.92))]:
    ex = MPCExpert(); t = float(ref.t0); s0 = ref.sample(t); x = np.concatenate([s0.p[0], s0.q[0], s0.v[0], s0.omega[0]])
    rows = []
    n = 505 if not math.isfinite(ref.t_end) else min(505, int((ref.t_end - t) / 0.05))
    for i in range(n):
        rows.append(np.concatenate([[t], x])); r = ex.solve(t, x, ref); x = simulate_model(x, r.command, 0.05, dt=0.005); t += 0.05
    np.save(f"docs/bench/mpc_2026-12-21/seq_{which}.npy", np.array(rows)); print(which, len(rows))
