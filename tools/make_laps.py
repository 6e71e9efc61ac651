"""Regenerate a track's reference laps (CSV + manifest under worlds/laps/<track>/) from their seeds."""

from bulletrace import cli
from bulletrace.trajectory import regenerate


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--track", default="flat", help="track name under worlds/ or a YAML path")
    ap.add_argument("--out", default=None, help="output folder (default worlds/laps/<track>)")
    ap.add_argument("--seed", type=cli.seed, default=0, help="generation seed")
    ap.add_argument("--replan", action="store_true", help="re-optimise the racing line instead of reusing it")
    ap.add_argument("--train", type=cli.nonneg_int, default=18, help="number of training laps")
    ap.add_argument("--test", type=cli.nonneg_int, default=18, help="number of test laps")
    return ap


def main(args) -> None:
    report = regenerate(args.track, args.out, seed=args.seed, replan=args.replan,
                        split_sizes={"train": args.train, "test": args.test})
    print(report.table())
    print(f"{'all' if report.all_feasible else 'NOT all'} laps feasible; {report.runtime_s:.1f} s")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
