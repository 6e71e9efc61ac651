"""Fly reference laps (or replay them) and write an episode dataset; resumes where it stopped.

The folder's config.json records the settings; a re-run into it with other settings is an
error naming what differs. summary.json: the table of the episodes asked for (rewritten
whenever it does not hold that table).

Examples:
  bulletrace collect --out runs/expert                         # the MPC expert over all 36 laps
  bulletrace collect --laps train_00 test_03 --reps 10 --perturb-pos 0.2 --perturb-vel 0.5
  bulletrace collect --mode replay --camera --gaze --features --out runs/attention_data
"""

import json
from pathlib import Path

from bulletrace.commands import cli
from bulletrace.files import refresh_text
from bulletrace.flights.collect import CollectConfig, collect, collected_rows, summary_table


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--out", type=cli.out_dir, default="runs/expert", help="dataset folder")
    ap.add_argument("--laps", nargs="*", default=[], help="lap names (train_00 ...) or splits (train, test)")
    cli.add_config_options(ap, CollectConfig(), FIELDS)
    ap.add_argument("--mode", choices=["expert", "replay"], default="expert", help="fly the expert or replay the laps")
    ap.add_argument("--camera", action="store_true", help="render FPV frames")
    ap.add_argument("--features", action="store_true", help="run the feature tracker on every frame")
    ap.add_argument("--gaze", action="store_true", help="add modelled gaze (rebuilds attention maps)")
    ap.add_argument("--no-frames", action="store_true", help="do not store frames")
    cli.add_backend_options(ap)
    return ap


FIELDS = ["track", "laps_dir", "repetitions", "perturb_pos", "perturb_vel", "width", "height", "camera_hz", "seed",
          "state_source"]


def main(args) -> None:
    cfg = CollectConfig(laps=args.laps, mode=args.mode, camera=args.camera or args.mode == "replay",
                        features=args.features, gaze=args.gaze, keep_frames=not args.no_frames,
                        **cli.config_values(args, FIELDS))
    with cli.output_dir(args.out):
        new = collect(cfg, args.out, workers=cli.backend(args))
    rows = collected_rows(cfg, args.out)
    print(summary_table(rows))
    summary = Path(args.out) / "summary.json"
    written = refresh_text(summary, json.dumps(rows, indent=1, default=float))
    if new:
        print(f"{len(new)} new, {len(rows) - len(new)} already on disk; dataset: {args.out}  "
              f"(index.json, one .h5 per episode; the table of these {len(rows)} episodes in {summary})")
    else:
        print(f"nothing new: all {len(rows)} episodes asked for were on disk (with the same settings); "
              + (f"{summary} rewritten (it did not hold their table)" if written else f"{summary} left as it was"))


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
