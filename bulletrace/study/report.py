"""The study's report, rebuilt from stored results alone (``bulletrace report``): no flying.

Reads under the study root ``attention/table1.json``, ``eval_<name>/results.json`` and
``offline.json``, ``dagger_<branch>/log.json``, and writes ``report.md``, ``report.json`` and
the figures: success bars with Wilson whiskers (train, test), a lap × controller success heat
map, gates-passed distributions, and top-down plots of a successful and a failed flight per
controller. The attention examples (Fig 4) are ``attention/examples.png``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from bulletrace.dataset import EpisodeDataset, read_episode
from bulletrace.evaluation.generalisation import generalisation_table, plot_generalisation
from bulletrace.evaluation.ladder import markdown as ladder_markdown
from bulletrace.evaluation.protocol import load_paths, wilson_interval, write_paths
from bulletrace.sim.track import load_track
from bulletrace.study.results import NAMES, PAPER_SUCCESS, offline_tables, success_table, training_table
from bulletrace.trajectory import lap_dir, load_lap
from bulletrace.types import BRANCHES
from bulletrace.viz.flight_plots import paths_plot
from bulletrace.viz.plots import save_figure

SHORT = {"attention_takeover": "Attention (takeover)", "attention_map": "Attention map (takeover)",
         "oracle": "Oracle (+ position)", "oracle_mixed": "Oracle, mixed tracks",
         "attention_mixed": "Attention, mixed tracks",
         "vision_gatemap": "GateNet + map (ours)", "gate_attention": "Attention + gate (ours)",
         "gate_tracks": "Tracks + gate (ours)", "gate_image": "RGB + gate (ours)"}  # bar labels of the variants

DEVIATIONS = [
    ("Reference laps are generated (minimum snap through the gates, the paper's lap-time statistics), "
     "not the pilots' flights", "smoother, more regular laps than human ones: likely easier to imitate"),
    ("Gaze comes from a model of how pilots look (upcoming gate, pursuit, saccades), not eye tracking",
     "attention maps are cleaner and more predictable than human gaze: the attention network's Table 1 "
     "is better than it would be on real gaze, and its features are gate-centred by construction"),
    ("PyBullet's TinyRenderer visuals (flat-shaded gates, procedural textures) instead of Flightmare/Unity",
     "fewer distractors and less texture for the feature tracker; domain gap to real images not studied"),
    ("No ImageNet weights: the attention encoder trains from scratch", "weaker, less general features"),
    ("CPU preset: attention net at 150×200 for 4 epochs; DAgger 5 rounds of 30 flights as in the paper, "
     "but 10 epochs per round over at most 12000 samples (tracks 6000, image 2000; the paper: 20 epochs over "
     "all); the image baseline sees 30×40 frames", "less training: lower success rates, most for the "
     "data-hungry image baseline"),
    ("Visual branches get dropout 0.5 on their features in training (ours)", "less overfitting of the "
     "training flights; without it the attention controller flew fewer gates (2.1 vs 4.2)"),
    ("The expert flies the first 0.5 s of each flight (the paper: 2 s), on the lap's straight-line lead-in",
     "the laps start at 17–19 m/s; 2 s back would start outside the arena. The network flies all ten gates"),
    ("The MPC labels each tick with a solve iterated to convergence for the visited state",
     "cleaner labels far from the expert's plan than a single real-time iteration"),
]


def _rows(folder: Path) -> list[dict[str, Any]]:
    return json.loads((folder / "results.json").read_text())["flights"]


def _figures(root: Path, names: list[str]) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    figs: dict[str, str] = {}
    data = {n: _rows(root / f"eval_{n}") for n in names}
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
    for ax, split in zip(axes, ("train", "test")):
        for i, n in enumerate(names):
            sel = [r for r in data[n] if r["split"] == split]
            if not sel:
                continue

            k = sum(r["success"] for r in sel)
            lo, hi = wilson_interval(k, len(sel))
            p = k / len(sel)
            ax.bar(i, 100 * p, color="tab:blue" if n != "expert" else "tab:grey")
            ax.errorbar(i, 100 * p, yerr=[[100 * max(p - lo, 0.0)], [100 * max(hi - p, 0.0)]], color="k", capsize=4)
            paper = PAPER_SUCCESS.get(n, {}).get(split)
            if paper:
                ax.plot(i, 100 * (paper[0] / paper[1] if paper[1] else paper[0]), "r_", ms=22, mew=2,
                        label="paper" if i == 1 else None)
        ax.set_xticks(range(len(names)), [SHORT.get(n, NAMES.get(n, n).split(" (")[0]) for n in names], rotation=30,
                      ha="right", fontsize=8)
        ax.set(title=f"{split} laps: success (95 % Wilson)", ylim=(0, 105))
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("success rate [%]")
    axes[0].legend(loc="center right", fontsize=8)
    figs["success"] = str(save_figure(fig, root / "report" / "success.png"))

    laps = sorted({r["lap"] for n in names for r in data[n]}, key=lambda s: (s.split("_")[0] != "train", s))
    grid = np.full((len(names), len(laps)), np.nan)
    for i, n in enumerate(names):
        for j, lap in enumerate(laps):
            wins = [float(r["success"]) for r in data[n] if r["lap"] == lap]
            if wins:
                grid[i, j] = np.mean(wins)
    fig, ax = plt.subplots(figsize=(max(8, 0.32 * len(laps)), 0.5 * len(names) + 1.5))
    im = ax.imshow(grid, vmin=0, vmax=1, cmap="RdYlGn", aspect="auto")
    ax.set_xticks(range(len(laps)), laps, rotation=90, fontsize=7)
    ax.set_yticks(range(len(names)), [NAMES.get(n, n) for n in names], fontsize=8)
    fig.colorbar(im, ax=ax, label="success rate")
    ax.set_title("success per lap and controller")
    figs["heatmap"] = str(save_figure(fig, root / "report" / "success_heatmap.png"))

    fig, ax = plt.subplots(figsize=(8, 3.5))
    bins = [k - 0.5 for k in range(12)]
    for n in names:
        ax.hist([r["gates"] for r in data[n]], bins=bins, histtype="step", lw=1.5, label=NAMES.get(n, n))
    ax.set(xlabel="gates passed (of 10)", ylabel="flights", title="gates passed per flight")
    ax.legend(fontsize=8)
    figs["gates"] = str(save_figure(fig, root / "report" / "gates_passed.png"))
    return figs


def _flight_plots(root: Path, names: list[str]) -> dict[str, str]:

    tr, out = load_track("flat"), {}
    for n in names:
        rows = _rows(root / f"eval_{n}")
        # the laps the evaluation flew (its recorded laps_dir; None: the shipped laps)
        laps = lap_dir("flat", json.loads((root / f"eval_{n}" / "results.json").read_text())["summary"]
                       .get("config", {}).get("laps_dir"))
        for label, pick in (("success", [r for r in rows if r["success"]]), ("failure", [r for r in rows
                                                                                        if not r["success"]])):
            if not pick:
                continue
            r = pick[0]
            h5 = root / f"eval_{n}" / "flights" / f"{r['episode']}.h5"
            if h5.exists():
                e = read_episode(h5, frames=False)[0]
                ep = np.column_stack([e.t, e.state[:, :3]])
            else:  # a committed study keeps only the paths (paths.npz), not the episode files
                ep = load_paths(root / f"eval_{n}" / "paths.npz")[r["episode"]]
            ref = load_lap(laps / f"{r['lap']}.csv", tr)
            why = "" if r["success"] else f", {r['gates']}/10 gates, {r['collision'] or 'no collision'}"
            out[f"{n}_{label}"] = str(paths_plot(root / "report" / f"top_down_{n}_{label}.png", tr,
                                                 [(r["episode"], ep)], ref, title=f"{NAMES.get(n, n)}: "
                                                                                   f"{r['episode']}{why}"))
    return out


PROBE_NAMES = {"encoder": "encoder features (the paper's 475) + context",
               "map": "pooled attention map + soft-argmax (479) + context",
               "moments": "soft-argmax of the map only (4) + context", "context": "context alone (no image)"}


def probe_table(probe: dict[str, Any]) -> str:
    """Markdown table of :func:`bulletrace.evaluation.probe.position_probe`'s result."""
    cfg = probe["config"]
    rows = ["| features | R² x (forward) | R² y (left) | R² z (up) |", "|---|---|---|---|"]
    for k, v in probe["features"].items():
        rows.append(f"| {PROBE_NAMES.get(k, k)} | " + " | ".join(f"{x:.2f}" for x in v["test_r2"]) + " |")
    return ("\n".join(rows) + f"\n\nThe camera at reference poses displaced by up to ±{cfg['offset_m']} m per axis, "
            f"{cfg['frames_per_lap']} frames per lap; an MLP fitted on the 18 training laps predicts the body-frame "
            "offset, scored on the 18 test laps (R² 1: read exactly; 0: no better than the mean). Context = the "
            "reference's attitude and velocity, which the controller also has (`bulletrace probe-features`).")


#: The order of a report's rows: the paper's four controllers, then ours.
BRANCH_ORDER = (*BRANCHES, "attention_takeover", "attention_map", "oracle", "vision_gatemap", "gate_attention",
                "gate_tracks", "gate_image")


def gate_probe_table(result: dict[str, Any]) -> str:
    """Relative range and bearing errors (RMS and median) of each input's next-gate estimate, test laps."""
    lines = ["| input | range RMS | range median | bearing RMS | bearing median | in view: range / bearing median |",
             "|---|---|---|---|---|---|"]
    for name, r in result["features"].items():
        a, v = r["all"], r["visible"]
        lines.append(f"| {name} | {100 * a['range_rms']:.0f} % | {100 * a['range_median_abs']:.0f} % | "
                     f"{a['bearing_rms_deg']:.1f}° | {a['bearing_median_deg']:.1f}° | "
                     f"{100 * v['range_median_abs']:.0f} % / {v['bearing_median_deg']:.1f}° |")
    share = result.get("visible_share", {}).get("test")
    if share is not None:
        lines += ["", f"The next gate's centre is in the image in {100 * share:.0f} % of the test frames; the ladder's "
                  "gate10 rung asks for 10 % and 2° (RMS)."]
    return "\n".join(lines)


def study_branches(root: str | Path) -> list[str]:
    """The controllers a study folder holds results of (an ``eval_<name>`` or ``dagger_<name>``
    folder; the expert is always its first row), in :data:`BRANCH_ORDER`, then by name.
    """
    root = Path(root)
    found = {p.name.split("_", 1)[1] for p in root.glob("eval_*") if p.is_dir()} | \
            {p.name.split("_", 1)[1] for p in root.glob("dagger_*") if p.is_dir()}
    found.discard("expert")
    return [b for b in BRANCH_ORDER if b in found] + sorted(found - set(BRANCH_ORDER))


def check_study(root: str | Path, branches: list[str] | None) -> list[str]:
    """The branches to report on: ``branches`` (each must be in the study) or all the study holds.
    ValueError (one line) for a folder with no results or a branch it does not hold.
    """
    root = Path(root)
    held = study_branches(root)
    has_any = held or (root / "eval_expert" / "results.json").exists() or (root / "attention" / "table1.json").exists()
    if not has_any:
        raise ValueError(f"--study {root}: holds no study results (no eval_*/, dagger_*/ or attention/table1.json; "
                         "a folder written by bulletrace reproduce or exported with --export)")
    if branches is None:
        return held
    unknown = [b for b in branches if b not in held]
    if unknown:
        raise ValueError(f"--branches {' '.join(unknown)}: not in {root} (it holds: {', '.join(held) or 'none'})")
    return list(branches)


def write_report(root: str | Path, branches: list[str]) -> Path:
    """Write ``report.md`` and ``report.json`` under ``root`` from its stored results."""
    root = Path(root)
    names = ["expert"] + [b for b in branches if (root / f"eval_{b}" / "results.json").exists()]
    names = [n for n in names if (root / f"eval_{n}" / "results.json").exists()]
    evals = {n: root / f"eval_{n}" for n in names}
    for folder in evals.values():  # evaluations flown before paths.npz existed
        if not (folder / "paths.npz").exists() and (folder / "flights" / "index.json").exists():
            write_paths(folder / "paths.npz", EpisodeDataset(folder / "flights"),
                        [r["episode"] for r in _rows(folder)])
    md = ["# bulletrace study report", ""]
    t1 = root / "attention" / "table1.md"
    if t1.exists():
        md += ["## Table 1: attention prediction (test laps)", "", t1.read_text(), "",
               "![attention examples](attention/examples.png)", ""]
    md += ["## Drone racing performance (Figs 5–6)", "", success_table(evals), ""]
    figs = _figures(root, names) if names else {}
    figs.update(_flight_plots(root, names) if names else {})
    md += [f"![{k}]({Path(v).relative_to(root)})" for k, v in figs.items() if k in ("success", "heatmap", "gates")]
    md += ["", "## Command errors against the MPC (Tables 2–3)", "",
           offline_tables({n: p for n, p in evals.items() if n != "expert"}), ""]
    runs = {b: root / f"dagger_{b}" for b in branches if (root / f"dagger_{b}" / "log.json").exists()}
    if runs:
        md += ["## Training (DAgger)", "", training_table(runs), ""]
    probe = root / "probe" / "probe.json"
    if probe.exists():
        md += ["## Position probe: what the visual features say about where the drone is", "",
               probe_table(json.loads(probe.read_text())), ""]
    ladder = root / "ladder" / "ladder.json"
    if ladder.exists():
        lad = json.loads(ladder.read_text())
        md += ["## What perception must deliver (ours): the privileged ladder", "",
               "State-only networks trained by DAgger as `oracle.pt`, each given one simulated measurement of the "
               "next gate (bulletrace/control/privileged.py) and labelled by one teacher (time: the paper's; line: "
               f"the racing line from the drone's progress); success on the flat laps ({lad['reps']} flight(s) per "
               "lap), 95 % Wilson.", "", ladder_markdown(lad["rows"]), ""]
    gate_probe = root / "probe" / "gate_probe.json"
    if gate_probe.exists():
        md += ["## Gate probe (ours): how well each input measures the next gate", "",
               gate_probe_table(json.loads(gate_probe.read_text())), ""]
    gen = root / "generalisation" / "generalisation.json"
    if gen.exists():
        g = json.loads(gen.read_text())
        md += ["## Generalisation (ours): unseen random tracks and the on-board estimate", "",
               f"Success [95 % Wilson] and share of gates passed: one flight per flat test lap on ground truth and "
               f"on the EKF's estimate (same seeds), and one test lap on each of {g['n_tracks']} random "
               f"track{'s' * (g['n_tracks'] != 1)} "
               f"(seeds from {g['seed']}) no controller trained on.", "",
               generalisation_table(g, NAMES), ""]

        (root / "report").mkdir(exist_ok=True)
        plot_generalisation(g, root / "report" / "generalisation.png",
                            {k: SHORT.get(k, NAMES.get(k, k).split(" (")[0]) for k in g["controllers"]})
        md += ["![generalisation](report/generalisation.png)", ""]
    md += ["## Deviations from the paper", ""] + [f"- {d} — *likely effect:* {e}" for d, e in DEVIATIONS]
    md += ["", "## Flights", ""] + [f"![{k}]({Path(v).relative_to(root)})" for k, v in figs.items()
                                    if k.endswith(("_success", "_failure"))]
    (root / "report.md").write_text("\n".join(md) + "\n")
    js = {"success": {n: json.loads((p / "results.json").read_text())["summary"] for n, p in evals.items()},
          "offline": {n: json.loads((p / "offline.json").read_text()) for n, p in evals.items()
                      if (p / "offline.json").exists()},
          "table1": json.loads((root / "attention" / "table1.json").read_text())
          if (root / "attention" / "table1.json").exists() else None,
          "training": {b: json.loads((p / "log.json").read_text()) for b, p in runs.items()},
          "probe": json.loads(probe.read_text()) if probe.exists() else None,
          "generalisation": json.loads(gen.read_text()) if gen.exists() else None,
          "figures": figs, "deviations": [d for d, _ in DEVIATIONS]}
    if ladder.exists():  # only when present: a study without them rebuilds to the same bytes
        js["ladder"] = json.loads(ladder.read_text())
    if gate_probe.exists():
        js["gate_probe"] = json.loads(gate_probe.read_text())
    (root / "report.json").write_text(json.dumps(js, indent=1, default=str))
    return root / "report.md"


# What a study keeps in a repository: every file the report is rebuilt from, none of the episodes.
_KEEP = {"probe": ("probe.json", "gate_probe.json"), "ladder": ("ladder.json", "ladder.md"),
         "generalisation": ("generalisation.json", "generalisation.md"),
         "eval": ("results.json", "offline.json", "paths.npz", "config.json"),
         "dagger": ("log.json", "log.png", "config.json"),
         "attention": ("table1.json", "table1.md", "examples.png")}


def export_study(root: str | Path, dest: str | Path, branches: list[str], force: bool = False) -> Path:
    """Copy the stored results of the study at ``root`` (small files only) to ``dest`` and
    write the report there: ``bulletrace report --study dest`` rebuilds it from them alone.
    Nothing is written under ``root``.

    A ``dest`` that exists and holds anything is refused unless ``force`` (an export replaces
    the report and the results it copies, so rows the new study lacks would be lost).
    """
    import shutil

    root, dest = Path(root), Path(dest)
    if dest.resolve() == root.resolve():
        raise ValueError(f"--export {dest}: is the study folder itself")
    if dest.exists() and (not dest.is_dir() or any(dest.iterdir())) and not force:
        raise ValueError(f"--export {dest}: exists and is not empty; its report and results would be replaced "
                         "(pass --force to do so, or export to a new folder)")
    folders = [("attention", "attention"), ("probe", "probe"), ("ladder", "ladder"),
               ("generalisation", "generalisation")] + \
              [(f"dagger_{b}", "dagger") for b in branches] + \
              [(f"eval_{n}", "eval") for n in ["expert", *branches]]
    for name, kind in folders:
        for f in _KEEP[kind]:
            if (root / name / f).exists():
                (dest / name).mkdir(parents=True, exist_ok=True)
                shutil.copyfile(root / name / f, dest / name / f)
    for name, _ in folders:  # evaluations flown before paths.npz existed: their paths, made into dest
        src = root / name
        if name.startswith("eval_") and not (src / "paths.npz").exists() and (src / "flights" / "index.json").exists():
            write_paths(dest / name / "paths.npz", EpisodeDataset(src / "flights"), [r["episode"] for r in _rows(src)])
    return write_report(dest, branches)
