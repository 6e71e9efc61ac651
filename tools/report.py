"""Rebuild a study's report (report.md, report.json, figures) from its stored results, without flying.

Example:
  python tools/report.py --study runs/study_cpu
"""

from bulletrace import cli


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--study", required=True, help="study folder written by tools/reproduce.py")
    ap.add_argument("--branches", nargs="*", default=["attention", "tracks", "image", "none"],
                    help="controllers to include")
    return ap


def main(args) -> None:
    from pathlib import Path

    from bulletrace.study_report import write_report

    if not Path(args.study).is_dir():
        raise FileNotFoundError(f"--study {args.study}: no such folder")
    print(f"wrote {write_report(args.study, args.branches)}")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
