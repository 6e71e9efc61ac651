"""Check that the MPC expert flies every reference lap: unperturbed, and 10× from perturbed starts.

Prints the per-lap table and the verdict, which covers exactly the laps and repetitions asked
for; episodes are kept under --out (resumable; each folder records its settings and a re-run
with other settings is an error naming what differs). report.json is written when this run
flew something (or when it is missing).
"""

import json
from pathlib import Path

from bulletrace import cli
from bulletrace.collect import check_expert, summary_table
from bulletrace.parallel import default_workers
from bulletrace.report import write_text_atomic


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--out", default="runs/expert_check", help="folder for the episodes and report.json")
    ap.add_argument("--track", default="flat", help="track name under worlds/ or a YAML path")
    ap.add_argument("--laps-dir", default=None,
                    help="the track's laps folder (default <track dir>/laps/<track file stem>)")
    ap.add_argument("--laps", nargs="*", default=[], help="lap names or splits; empty = all")
    ap.add_argument("--reps", type=cli.positive_int, default=10, help="perturbed repetitions per lap")
    ap.add_argument("--perturb-pos", type=cli.nonneg_float, default=0.2, help="m, uniform ± start position noise")
    ap.add_argument("--perturb-vel", type=cli.nonneg_float, default=0.5, help="m/s, uniform ± start velocity noise")
    ap.add_argument("--workers", type=cli.positive_int, default=default_workers(), help="worker processes")
    return ap


def main(args) -> None:
    with cli.output_dir(args.out):
        r = check_expert(args.out, args.workers, args.reps, args.perturb_pos, args.perturb_vel, args.laps,
                         args.track, laps_dir=args.laps_dir)
    print(summary_table(r["nominal_rows"]))
    print(f"\nunperturbed: {r['nominal_pass']}/{r['nominal_total']} laps through all gates with mean error "
          f"<= {r['criteria']['mean_limit_m']} m and max <= {r['criteria']['max_limit_m']} m "
          f"(mean of means {r['nominal_mean_err_m']:.3f} m, worst max {r['nominal_worst_max_err_m']:.3f} m)")
    print(f"perturbed (±{args.perturb_pos} m, ±{args.perturb_vel} m/s, {args.reps} reps): "
          f"{100 * r['perturbed_success']:.1f}% of {r['perturbed_total']} flights passed all gates "
          f"(worst max error {r['perturbed_worst_max_err_m']:.3f} m); MPC failures: {r['mpc_failures']}")
    report = Path(args.out) / "report.json"
    if r["new_flights"] or not report.exists():
        write_text_atomic(report, json.dumps({k: v for k, v in r.items() if k != "nominal_rows"}, indent=1))
        print(f"wrote {report}")
    else:
        print(f"nothing new flown: {report} left as it was")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
