"""Which teacher can a camera learn from? The labels' predictability from what each input carries.

For the states the expert visited (episodes of :func:`bulletrace.flights.collect.collect`, from
perturbed starts), every labelled row gets two labels:

- ``time``: the paper's teacher, the MPC tracking the *time-indexed* reference (the recorded
  ``expert_command``);
- ``progress``: the MPC tracking the reference from the drone's *progress* along it, τ(p): the
  reference time whose position is nearest the drone's, searched forward from the previous τ
  (:func:`bulletrace.control.teachers.progress_times`, the ``line`` teacher's search). Its label
  depends on where the drone is relative to the path, not
  on the clock;
- ``nominal``: the MPC tracking, from the drone's progress along it, the lap set's optimised
  racing line (:func:`bulletrace.trajectory.nominal_lap`): one line for every lap, fixed relative
  to the gates, where the per-lap references carry each lap's own crossing offsets.

Small MLPs (one step, no history) are fitted on the training laps' rows and scored on the test
laps' (R² of the four normalised commands) from nested inputs: ``blind`` (the DDA state branch:
R, v, ω of the drone and of the reference at the clock time), ``+gate`` (the next gate's centre
in the body frame: what perception can deliver), ``+gate_noisy`` (that centre with 10 % of its
range as noise), ``+p_err`` (p − p_ref at the clock time: the oracle's input) and ``+p_err_own``
(p minus the position the teacher itself tracks: its own oracle). A teacher
whose labels are predicted from ``+gate`` about as well as from ``+p_err`` is one a camera can
learn from; one whose labels need ``p_err`` is not. No flight, minutes of CPU.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from bulletrace.control.controller import load_controller
from bulletrace.control.dda_inputs import state_features
from bulletrace.control.mpc import MPCConfig, MPCExpert
from bulletrace.control.privileged import gate_centre_body
from bulletrace.control.teachers import progress_times
from bulletrace.dataset import EpisodeDataset
from bulletrace.flights.laps import flight_seeds, select_laps
from bulletrace.flights.policy_flights import DaggerMixer
from bulletrace.flights.rollout import RolloutConfig, rollout
from bulletrace.sim.race import next_gate_at
from bulletrace.sim.track import Track, load_track
from bulletrace.sim.world import World, WorldConfig
from bulletrace.trajectory import lap_dir, load_lap, nominal_lap

INPUTS = ("blind", "+gate", "+gate_noisy", "+p_err", "+p_err_own")
TEACHERS = ("time", "progress", "nominal")


def _rows(ep: Any, track: Track, laps: dict[Any, Any], rng: np.random.Generator) -> dict[str, np.ndarray] | None:
    """Inputs and labels of an episode's labelled rows (None when it has none)."""
    rows = np.flatnonzero(ep.label_fresh & ep.solve_ok)
    if len(rows) < 5:
        return None
    lap = laps[ep.meta["lap"]]
    state, ref, t = ep.state[rows], ep.reference[rows], ep.t[rows]
    gate = next_gate_at(ep.events.get("gate_times", []), t, track.n_gates)
    centre = gate_centre_body(track, gate, state[:, :3], state[:, 3:7])
    noisy = centre + rng.normal(size=centre.shape) * 0.1 * np.linalg.norm(centre, axis=1, keepdims=True)
    blind = state_features(state, ref)
    p_err = state[:, :3] - ref[:, :3]
    out = {"blind": blind, "+gate": np.hstack([blind, centre]), "+gate_noisy": np.hstack([blind, noisy]),
           "+p_err": np.hstack([blind, p_err]), "time": ep.expert_command[rows], "+p_err_own:time": p_err}
    for teacher, line in (("progress", lap), ("nominal", laps[("nominal", ep.meta["lap"])])):
        expert = MPCExpert(MPCConfig())
        taus = progress_times(state[:, :3], t, line)
        out[teacher] = np.array([expert(tau, s, line).command for tau, s in zip(taus, state)])
        out[f"+p_err_own:{teacher}"] = state[:, :3] - line.sample(taus).p
        if teacher == "progress":
            out["tau_minus_t"] = taus - t
    out["split"] = np.array([ep.meta["split"]] * len(rows))
    return out


def student_states(out: str | Path, checkpoint: str | Path, track: str = "flat", reps: int = 2,
                   takeover_m: float = 1.0, release_m: float = 0.3, seed: int = 0, progress: bool = True) -> Path:
    """Flights of a controller (e.g. the blind ``models/none.pt``) on every lap of ``track``, the MPC
    expert labelling every tick and taking over beyond ``takeover_m`` from the reference (until back
    within ``release_m``): the states a student visits, kept in an episode dataset (resumable).
    """
    from tqdm import tqdm


    tr = load_track(track)
    ds = EpisodeDataset(out)
    world = World(tr, WorldConfig(camera=None))
    ctrl = load_controller(checkpoint)
    expert = MPCExpert(MPCConfig(rate_hz=ctrl.rate_hz))
    entries = select_laps(tr)
    todo = [(e, r) for e in entries for r in range(reps) if f"{Path(e['file']).stem}_r{r:02d}" not in ds.index]
    for entry, rep in tqdm(todo, desc="student flights", unit="flight", disable=not progress):
        name = Path(entry["file"]).stem
        lap = load_lap(lap_dir(track) / entry["file"], tr)
        rng = np.random.default_rng(flight_seeds(seed, entry["seed"], rep))
        mixer = DaggerMixer(lap.t0 + 0.5, 1e9, 0.0, np.zeros(4), rng, expert.config.u_min, expert.config.u_max,
                            takeover_m, release_m)
        ep = rollout(world, ctrl, lap, expert=expert, config=RolloutConfig(record_hz=ctrl.rate_hz, camera_hz=None),
                     mixer=mixer, rng=rng)
        ep.meta.update({"lap": name, "split": entry["split"], "repetition": rep, "takeovers": mixer.takeovers})
        ds.add(f"{name}_r{rep:02d}", ep, {"gates": ep.gates_passed, "takeovers": mixer.takeovers})
    world.close()
    return Path(out)


def collect_rows(dataset: str | Path, track: str = "flat", seed: int = 0) -> dict[str, np.ndarray]:
    """Every labelled row of the dataset's episodes, with every teacher's label (relabelled here)."""
    tr = load_track(track)
    ds = EpisodeDataset(dataset)
    laps: dict[Any, Any] = {}  # lap name -> lap, ("nominal", lap name) -> the racing line at its lap time
    parts = []
    rng = np.random.default_rng(seed)
    for _, ep, _ in ds:
        lap_name = ep.meta["lap"]
        if lap_name not in laps:
            laps[lap_name] = load_lap(lap_dir(track) / f"{lap_name}.csv", tr)
            laps[("nominal", lap_name)] = nominal_lap(lap_dir(track), tr, laps[lap_name].lap_time)
        r = _rows(ep, tr, laps, rng)
        if r is not None:
            parts.append(r)
    if not parts:
        raise ValueError(f"{dataset}: no labelled rows (an expert collection: bulletrace collect)")
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def fit_r2(x_train: np.ndarray, y_train: np.ndarray, x_test: np.ndarray, y_test: np.ndarray, seed: int = 0,
           epochs: int = 60, hidden: int = 128) -> float:
    """Test R² (mean over the four commands, normalised by the training statistics) of an MLP
    fitted on the training rows.
    """
    torch.manual_seed(seed)
    mx, sx = x_train.mean(0), x_train.std(0) + 1e-6
    my, sy = y_train.mean(0), y_train.std(0) + 1e-6
    xt = torch.tensor((x_train - mx) / sx, dtype=torch.float32)
    yt = torch.tensor((y_train - my) / sy, dtype=torch.float32)
    net = torch.nn.Sequential(torch.nn.Linear(xt.shape[1], hidden), torch.nn.ReLU(), torch.nn.Linear(hidden, hidden),
                              torch.nn.ReLU(), torch.nn.Linear(hidden, yt.shape[1]))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    g = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        for idx in torch.randperm(len(xt), generator=g).split(256):
            opt.zero_grad()
            torch.nn.functional.mse_loss(net(xt[idx]), yt[idx]).backward()
            opt.step()
    with torch.no_grad():
        pred = net(torch.tensor((x_test - mx) / sx, dtype=torch.float32)).numpy()
    yz = (y_test - my) / sy
    r2 = 1 - ((pred - yz) ** 2).sum(0) / ((yz - yz.mean(0)) ** 2).sum(0)
    return float(np.mean(r2))


def teacher_table(rows: dict[str, np.ndarray], seeds: tuple[int, ...] = (0,)) -> dict[str, Any]:
    """R² on the test laps for every (teacher, input), the mean over fits with ``seeds`` (and each
    fit's), and how far progress and clock drift apart.
    """
    train, test = rows["split"] == "train", rows["split"] == "test"
    result: dict[str, Any] = {"rows": {"train": int(train.sum()), "test": int(test.sum())}, "seeds": list(seeds),
                              "tau_minus_t_s": {"median_abs": float(np.median(np.abs(rows["tau_minus_t"]))),
                                                "p95_abs": float(np.percentile(np.abs(rows["tau_minus_t"]), 95))},
                              "r2": {}, "r2_per_seed": {}}
    for teacher in TEACHERS:
        inputs = {inp: rows[inp] for inp in INPUTS if inp != "+p_err_own"}
        inputs["+p_err_own"] = np.hstack([rows["blind"], rows[f"+p_err_own:{teacher}"]])
        per = {inp: [fit_r2(x[train], rows[teacher][train], x[test], rows[teacher][test], sd) for sd in seeds]
               for inp, x in inputs.items()}
        result["r2_per_seed"][teacher] = per
        result["r2"][teacher] = {inp: float(np.mean(v)) for inp, v in per.items()}
    return result


def markdown(result: dict[str, Any]) -> str:
    """The R² table (mean over the fits' seeds; with several seeds, their range in brackets)."""
    lines = ["| teacher | " + " | ".join(INPUTS) + " |", "|---|" + "---|" * len(INPUTS)]
    for teacher, r in result["r2"].items():
        per = result.get("r2_per_seed", {}).get(teacher, {})
        cells = [f"{r[i]:.3f}" + (f" [{min(per[i]):.3f}, {max(per[i]):.3f}]" if len(per.get(i, [])) > 1 else "")
                 for i in INPUTS]
        lines.append(f"| {teacher} | " + " | ".join(cells) + " |")
    d = result["tau_minus_t_s"]
    lines += ["", f"Rows: {result['rows']['train']} train, {result['rows']['test']} test; |τ − t|: median "
              f"{d['median_abs']:.3f} s, 95th percentile {d['p95_abs']:.3f} s; fit seeds {result.get('seeds', [0])}."]
    return "\n".join(lines)


__all__ = ["INPUTS", "TEACHERS", "collect_rows", "fit_r2", "markdown",
           "student_states", "teacher_table"]
