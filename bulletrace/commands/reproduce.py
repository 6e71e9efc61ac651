"""Reproduce the paper's study end to end: attention data and network (Table 1), DAgger for the
four controllers, offline command errors (Tables 2-3), closed-loop evaluation (Figs 5-6) with
the MPC expert as a reference row, and the report — as resumable stages under --out.

Presets: smoke (toy scale, minutes), cpu (this 2-core machine, hours), paper (the paper's scale).
A finished stage is skipped when its settings are the same; other settings in the same folder
are an error saying what differs. --from models/ takes the trained networks from there.

Examples:
  bulletrace reproduce --preset smoke --out runs/smoke
  bulletrace reproduce --preset cpu --from models/ --workers 2
"""

from bulletrace.commands import cli
from bulletrace.tables import table
from bulletrace.types import BRANCHES


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--preset", choices=["smoke", "cpu", "paper"], default="cpu", help="study size")
    ap.add_argument("--out", type=cli.out_dir, default=None, help="study folder (default runs/study_<preset>)")
    ap.add_argument("--from", dest="models", type=cli.existing_dir, default=None,
                    help="folder of trained models to use (e.g. models/)")
    ap.add_argument("--branches", nargs="*", default=list(BRANCHES), choices=BRANCHES,
                    help="controllers to train and fly")
    ap.add_argument("--laps-dir", default=None,
                    help="the flat track's laps folder (default the shipped worlds/laps/flat)")
    cli.add_backend_options(ap)
    return ap


def main(args) -> None:
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.study.pipeline import reproduce

    out = args.out or f"runs/study_{args.preset}"
    with cli.output_dir(out):
        rows = reproduce(out, args.preset, args.models, cli.backend(args), tuple(args.branches),
                         laps_dir=args.laps_dir)
    print(table(rows, ["stage", "wall_min", "key", "skipped"], digits=1))
    print(f"report: {out}/report.md")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
