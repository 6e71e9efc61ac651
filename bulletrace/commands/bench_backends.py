"""Backend benchmark: the same evaluation flights with the process backend and Ray, 1 and 2 workers.

Prints (and with --out writes) JSON: flights/s per run, Ray's speed-up from 1 to 2 workers
(target >= 1.8x on 2 cores) and Ray's overhead against the process backend at 2 workers
(target <= 5 %); Ray's start-up is timed apart (ray_start_s).

Example:
  bulletrace bench-backends --out runs/bench_backends.json
"""

import json

from bulletrace.commands import cli
from bulletrace.files import write_text_atomic


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--ckpt", type=cli.shipped_or_file, default="oracle", help="controller checkpoint")
    ap.add_argument("--laps", type=cli.positive_int, default=18, help="test laps flown (at most 18)")
    ap.add_argument("--reps", type=cli.FIELD_OPTIONS["repetitions"][1], default=2, help="flights per lap")
    ap.add_argument("--out", type=cli.out_file, default=None, help="also write the JSON to this file")
    cli.add_trust_unsigned(ap, "ckpt")
    return ap


def main(args) -> None:
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.bench.soak import bench_backends

    if args.laps > 18:
        raise ValueError(f"--laps {args.laps}: the flat track has 18 test laps")
    text = json.dumps(bench_backends(args.ckpt, args.laps, args.reps), indent=2)
    print(text)
    if args.out:
        write_text_atomic(args.out, text + "\n")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
