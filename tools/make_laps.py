"""Regenerate a track's reference laps (CSV + manifest under worlds/laps/<track>/) from their seeds."""

import argparse

from bulletrace.trajectory import regenerate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--track", default="flat", help="track name under worlds/ or a YAML path")
    ap.add_argument("--out", default=None, help="output folder (default worlds/laps/<track>)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--replan", action="store_true", help="re-optimise the racing line instead of reusing it")
    ap.add_argument("--train", type=int, default=18, help="number of training laps")
    ap.add_argument("--test", type=int, default=18, help="number of test laps")
    args = ap.parse_args()
    report = regenerate(args.track, args.out, seed=args.seed, replan=args.replan,
                        split_sizes={"train": args.train, "test": args.test})
    print(report.table())
    print(f"{'all' if report.all_feasible else 'NOT all'} laps feasible; {report.runtime_s:.1f} s")


if __name__ == "__main__":
    main()
