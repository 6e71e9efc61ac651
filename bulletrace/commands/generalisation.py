"""Generalisation (beyond the paper): controllers on unseen random tracks and on estimated state.

For each controller: one flight per flat test lap on ground truth and on the on-board EKF's
estimate (same seeds), and one test lap on each of --tracks random tracks (seeds from --seed;
controllers trained with `train_controller.py --random-tracks` used seeds from 10000).
Prints the table; writes generalisation.json and generalisation.md under --out (resumable).

Examples:
  bulletrace generalisation --ckpt expert models/oracle.pt models/attention.pt
  bulletrace generalisation --ckpt oracle_mixed=runs/dagger_oracle_mixed/latest.pt --tracks 20
"""

from pathlib import Path

from bulletrace.commands import cli
from bulletrace.config import MAX_RANDOM_TRACKS


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--ckpt", nargs="+", required=True,
                    help="controllers: 'expert', checkpoint paths (named by file stem) or NAME=PATH")
    ap.add_argument("--tracks", type=cli.bounded_int(1, MAX_RANDOM_TRACKS, "tracks"), default=20,
                    help="unseen random tracks")
    ap.add_argument("--seed", type=cli.seed, default=0, help="first random-track seed")
    ap.add_argument("--out", type=cli.out_dir, default="runs/generalisation", help="output folder")
    cli.add_backend_options(ap)
    cli.add_trust_unsigned(ap, "ckpt")
    return ap


def main(args) -> None:
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.evaluation.generalisation import generalisation, generalisation_table

    controllers = {}
    for item in args.ckpt:
        name, _, path = item.rpartition("=") if "=" in item else (Path(item).stem, "", item)
        if path != "expert" and not Path(path).is_file():
            raise FileNotFoundError(f"--ckpt {item}: no such checkpoint file")
        controllers[name or Path(path).stem] = path
    with cli.output_dir(args.out):
        res = generalisation(args.out, controllers, args.tracks, args.seed, cli.backend(args))
    print(generalisation_table(res))
    print(f"wrote {args.out}/generalisation.json, {args.out}/generalisation.md")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
