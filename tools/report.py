"""Rebuild a study's report (report.md, report.json, figures) from its stored results, without flying.

Examples:
  python tools/report.py --study runs/study_cpu
  python tools/report.py --study docs/study                            # the committed CPU-preset study
  python tools/report.py --study runs/study_cpu --export docs/study    # keep its small results there
"""

from bulletrace import cli


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--study", required=True, help="study folder written by tools/reproduce.py")
    ap.add_argument("--branches", nargs="*", default=["attention", "tracks", "image", "none"],
                    help="controllers to include")
    ap.add_argument("--export", default=None,
                    help="also copy the stored results (no episode files) to this folder and write the report there")
    return ap


def main(args) -> None:
    from pathlib import Path

    from bulletrace.study_report import export_study, write_report

    if not Path(args.study).is_dir():
        raise FileNotFoundError(f"--study {args.study}: no such folder")
    if args.export:
        print(f"wrote {export_study(args.study, args.export, args.branches)}")
    else:
        print(f"wrote {write_report(args.study, args.branches)}")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
