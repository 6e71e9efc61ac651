"""Run bulletrace's speed benchmarks on one core and print (and optionally write) JSON."""

import json
import os
import platform
import sys
from typing import Any

from bulletrace.apps import cli
from bulletrace.apps.bench import BENCHMARKS


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--only", nargs="*", choices=sorted(BENCHMARKS), help="run only these benchmarks")
    ap.add_argument("--out", type=cli.out_file, help="also write the JSON to this file")
    ap.add_argument("--all-cores", action="store_true", help="do not pin the process to one core")
    return ap


def main(args) -> None:
    if not args.all_cores and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
        import cv2

        cv2.setNumThreads(1)  # one core: OpenCV's pool would only contend with itself
    results: dict[str, Any] = {"python": sys.version.split()[0], "machine": platform.machine(),
               "cores_used": 1 if not args.all_cores else os.cpu_count()}
    for name in args.only or BENCHMARKS:
        print(f"running {name} ...", file=sys.stderr)
        results[name] = BENCHMARKS[name]()
    text = json.dumps(results, indent=2)
    print(text)
    if args.out:
        from bulletrace.files import write_text_atomic

        write_text_atomic(args.out, text + "\n")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
