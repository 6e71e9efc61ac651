"""Make a track's reference laps (CSV per lap + manifest.yaml) from their seeds.

The laps go where every tool looks for them, next to the track file:
<track file's folder>/laps/<track file's stem>/ (--out overrides; the other tools then need
the same folder as --laps-dir). The manifest records the track's gates/arena hash: the laps
cannot be flown on another track by mistake. Existing laps made with other settings, the
shipped laps (worlds/laps/) and re-planning existing laps need --force.

Examples:
  bulletrace make-laps --track ~/tracks/mine.yaml --train 2 --test 2 --lap-time 9
  bulletrace make-laps --track ~/tracks/mine.yaml --speed 12
  bulletrace make-laps --track flat --out runs/laps/flat      # regenerate the shipped laps elsewhere
"""

from bulletrace.commands import cli
from bulletrace.trajectory import regenerate
from bulletrace.trajectory.lapsets import MAX_LAPS_PER_SPLIT


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--track", default="flat", help="track name under worlds/ or a YAML path")
    ap.add_argument("--out", type=cli.out_dir, default=None,
                    help="output folder (default <track dir>/laps/<track file stem>)")
    ap.add_argument("--seed", type=cli.seed, default=0, help="generation seed")
    speed = ap.add_mutually_exclusive_group()
    speed.add_argument("--lap-time", type=cli.positive_float, default=None,
                       help="s, median target lap time of the training laps (the others spread around it "
                            "as in the paper: 0.92x to 1.24x); default: the paper's times on flat, else "
                            "1.08x the fastest feasible for the fastest lap")
    speed.add_argument("--speed", type=cli.positive_float, default=None,
                       help="m/s, mean speed along the racing line at the median lap time (instead of --lap-time)")
    ap.add_argument("--replan", action="store_true", help="re-optimise the racing line instead of reusing it")
    ap.add_argument("--train", type=cli.bounded_int(0, MAX_LAPS_PER_SPLIT, "train"), default=18,
                    help="number of training laps")
    ap.add_argument("--test", type=cli.bounded_int(0, MAX_LAPS_PER_SPLIT, "test"), default=18,
                    help="number of test laps")
    ap.add_argument("--force", action="store_true",
                    help="replace existing laps made with other settings (or the shipped laps)")
    return ap


def main(args) -> None:
    report = regenerate(args.track, args.out, seed=args.seed, replan=args.replan,
                        split_sizes={"train": args.train, "test": args.test}, lap_time=args.lap_time,
                        speed=args.speed, force=args.force)
    print(report.table())
    print(report.summary())
    print(f"{'all' if report.all_feasible else 'NOT all'} laps feasible; {report.runtime_s:.1f} s; "
          f"laps in {report.out_dir}")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
