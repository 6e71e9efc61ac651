"""Soak run: many short episodes in one process and in one Ray worker; RSS growth reported.

Each episode builds a world (a PyBullet client and its renderer), renders FPV frames, runs
the controller's network every tick and closes it all. RSS is sampled every --every episodes;
growth: the median of the last quarter of the samples against that of the first quarter after
the warm-up (target: <= 5 %). Writes the
samples and the verdict as JSON (--out) and prints a table.

Example:
  OMP_NUM_THREADS=1 bulletrace soak --episodes 500 --out runs/soak.json
"""

import json
from pathlib import Path

from bulletrace.commands import cli
from bulletrace.tables import table, write_text_atomic


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--episodes", type=cli.positive_int, default=500, help="episodes per mode")
    ap.add_argument("--warmup", type=cli.nonneg_int, default=50, help="episodes before the growth baseline")
    ap.add_argument("--every", type=cli.positive_int, default=10, help="RSS sample interval, episodes")
    ap.add_argument("--ckpt", type=cli.shipped_or_file, default="oracle", help="controller checkpoint")
    ap.add_argument("--modes", nargs="+", choices=["process", "ray"], default=["process", "ray"],
                    help="where the episodes run")
    ap.add_argument("--out", type=cli.out_file, default="runs/soak.json", help="JSON report")
    cli.add_trust_unsigned(ap, "ckpt")
    return ap


def main(args) -> None:
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.bench.soak import soak

    if args.warmup >= args.episodes:
        raise ValueError(f"--warmup {args.warmup}: expected fewer than --episodes ({args.episodes})")
    res = soak(args.episodes, args.ckpt, tuple(args.modes), warmup=args.warmup, every=args.every)
    rows = [{"mode": m, "episodes": r["episodes"], "RSS after warm-up MiB": r["rss_after_warmup_mib"],
             "RSS end MiB": r["rss_end_mib"], "RSS max MiB": r["rss_max_mib"],
             "growth %": 100 * r["growth"], "wall s": r["wall_s"],
             "ok (<= 5 %)": r["growth"] <= 0.05} for m, r in res.items()]
    print(table(rows, digits=1))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(Path(args.out), json.dumps(res, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
