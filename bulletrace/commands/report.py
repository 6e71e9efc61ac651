"""Rebuild a study's report (report.md, report.json, figures) from its stored results, without flying.

Examples:
  bulletrace report --study docs/study --export runs/report       # the committed CPU-preset study, rebuilt there
  bulletrace report --study runs/study_cpu --force                # rewrite the report inside the study folder
  bulletrace report --study runs/study_cpu --export runs/kept     # keep its small results there

Nothing is written into the --study folder unless --force is given: without --export, the report
would be rewritten there (report.md, report.json, the figures), so that needs --force.
--branches defaults to every controller the study holds; naming one it does not hold is an error.
--export refuses a folder that is not empty unless --force (its rows would be replaced).
"""

from bulletrace.commands import cli


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--study", type=cli.existing_dir, required=True,
                    help="study folder written by bulletrace reproduce")
    ap.add_argument("--branches", nargs="+", default=None,
                    help="controllers to include (default: all the study holds)")
    ap.add_argument("--export", "--out", dest="export", type=cli.out_dir, default=None,
                    help="also copy the stored results (no episode files) to this folder and write the report there")
    ap.add_argument("--force", action="store_true",
                    help="without --export: rewrite the report inside the study folder; with it: let --export "
                         "replace a folder that is not empty")
    return ap


def main(args) -> None:
    from pathlib import Path

    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.study.report import check_study, export_study, write_report

    branches = check_study(Path(args.study), args.branches)
    if not args.export and not args.force:
        raise ValueError(f"--study {args.study}: the report would be rewritten inside the study folder (report.md, "
                         "report.json, figures); pass --force to do so, or --export FOLDER to write it elsewhere")
    if args.export:
        print(f"wrote {export_study(args.study, args.export, branches, force=args.force)}")
    else:
        print(f"wrote {write_report(args.study, branches)}")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
