"""Fly reference laps (or replay them) and write an episode dataset; resumes where it stopped.

Examples:
  python tools/collect.py --out runs/expert                         # the MPC expert over all 36 laps
  python tools/collect.py --laps train_00 test_03 --reps 10 --perturb-pos 0.2 --perturb-vel 0.5
  python tools/collect.py --mode replay --camera --gaze --features --out runs/attention_data
"""

import argparse
import json
from pathlib import Path

from bulletrace.collect import CollectConfig, collect, summary_table
from bulletrace.parallel import default_workers


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="runs/expert", help="dataset folder")
    ap.add_argument("--track", default="flat")
    ap.add_argument("--laps", nargs="*", default=[], help="lap names (train_00 ...) or splits (train, test)")
    ap.add_argument("--reps", type=int, default=1, help="repetitions per lap")
    ap.add_argument("--perturb-pos", type=float, default=0.0, help="m, uniform ± initial position noise")
    ap.add_argument("--perturb-vel", type=float, default=0.0, help="m/s, uniform ± initial velocity noise")
    ap.add_argument("--mode", choices=["expert", "replay"], default="expert")
    ap.add_argument("--camera", action="store_true", help="render FPV frames")
    ap.add_argument("--width", type=int, default=400)
    ap.add_argument("--height", type=int, default=300)
    ap.add_argument("--camera-hz", type=float, default=15.0)
    ap.add_argument("--features", action="store_true", help="add feature tracks per frame")
    ap.add_argument("--gaze", action="store_true", help="add modelled gaze (rebuilds attention maps)")
    ap.add_argument("--no-frames", action="store_true", help="do not store frames")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=default_workers())
    args = ap.parse_args()
    cfg = CollectConfig(track=args.track, laps=args.laps, repetitions=args.reps, perturb_pos=args.perturb_pos,
                        perturb_vel=args.perturb_vel, mode=args.mode, camera=args.camera or args.mode == "replay",
                        width=args.width, height=args.height, camera_hz=args.camera_hz, features=args.features,
                        gaze=args.gaze, keep_frames=not args.no_frames, seed=args.seed)
    rows = collect(cfg, args.out, workers=args.workers)
    print(summary_table(rows))
    summary = Path(args.out) / "summary.json"
    summary.write_text(json.dumps(rows, indent=1, default=float))
    print(f"dataset: {args.out}  (index.json, one .h5 per episode; this run's table in {summary})")


if __name__ == "__main__":
    main()
