"""Run bulletrace's speed benchmarks on one core and print (and optionally write) JSON.

--profile BRANCH instead profiles one branch's control tick (front end and network on 400×300
frames along test_00) and prints where its time goes, as JSON (docs/bench.md).

--versus-gpd SOURCE instead flies the same camera flight in gym-pybullet-drones (installed from
SOURCE, a pip requirement, into a scratch virtualenv: never a dependency) and in bulletrace, and
prints both and their ratio (bulletrace/bench/gpd.py says what is flown).

--rounds RUN_DIR ... instead reads DAgger runs' log.json and tabulates where each round's wall
time went (flying, training, the flights' parts) and rounds per hour (bulletrace/bench/rounds.py).
"""

import json
import os
import platform
import sys
from pathlib import Path
from typing import Any

from bulletrace.bench.gpd import side_by_side
from bulletrace.bench.rounds import format_round_split, round_split
from bulletrace.bench.suite import BENCHMARKS
from bulletrace.commands import cli
from bulletrace.files import write_text_atomic
from bulletrace.types import BRANCHES


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--only", nargs="*", choices=sorted(BENCHMARKS), help="run only these benchmarks")
    ap.add_argument("--out", type=cli.out_file, help="also write the JSON to this file")
    ap.add_argument("--all-cores", action="store_true", help="do not pin the process to one core")
    ap.add_argument("--profile", choices=list(BRANCHES), default=None,
                    help="profile this branch's control tick instead (the top functions by own time)")
    ap.add_argument("--versus-gpd", metavar="SOURCE", default=None,
                    help="side by side with gym-pybullet-drones installed from SOURCE (a checkout's path, "
                         "git+https://github.com/utiasDSL/gym-pybullet-drones, or an index name)")
    ap.add_argument("--rounds", nargs="+", type=cli.existing_dir, default=None, metavar="RUN_DIR",
                    help="tabulate these DAgger runs' rounds from their log.json instead (nothing is run)")
    ap.add_argument("--gpd-venv", type=Path, default=None,
                    help="the scratch virtualenv for --versus-gpd (default ~/.cache/bulletrace/gpd-venv)")
    return ap


def main(args) -> None:
    if not args.all_cores and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
        import cv2

        cv2.setNumThreads(1)  # one core: OpenCV's pool would only contend with itself
    results: dict[str, Any] = {"python": sys.version.split()[0], "machine": platform.machine(),
               "cores_used": 1 if not args.all_cores else os.cpu_count()}
    if args.rounds is not None:
        results["rounds"] = round_split(args.rounds)
        print(format_round_split(results["rounds"]), file=sys.stderr)
    if args.profile is not None:
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.bench.suite import profile_tick

        results["profile"] = profile_tick(args.profile)
    if args.versus_gpd is not None:
        print("setting up gym-pybullet-drones and flying both (a few minutes) ...", file=sys.stderr)
        results["versus_gpd"] = side_by_side(args.versus_gpd, args.gpd_venv)
    instead = args.profile is not None or args.versus_gpd is not None or args.rounds is not None
    for name in (args.only or BENCHMARKS) if not instead else []:
        print(f"running {name} ...", file=sys.stderr)
        results[name] = BENCHMARKS[name]()
    text = json.dumps(results, indent=2)
    print(text)
    if args.out:
        write_text_atomic(args.out, text + "\n")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
