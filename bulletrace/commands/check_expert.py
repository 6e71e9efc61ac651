"""Check that the MPC expert flies every reference lap: unperturbed, and 10× from perturbed starts.

Prints the per-lap table and the verdict, which covers exactly the laps and repetitions asked
for; episodes are kept under --out (resumable; each folder records its settings and a re-run
with other settings is an error naming what differs). report.json is written when this run
flew something (or when it is missing).
"""

import json
from pathlib import Path

from bulletrace.commands import cli
from bulletrace.files import holds_json, write_text_atomic
from bulletrace.flights.collect import CollectConfig, check_expert, summary_table


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--out", type=cli.out_dir, default="runs/expert_check",
                    help="folder for the episodes and report.json")
    ap.add_argument("--laps", nargs="*", default=[], help="lap names or splits; empty = all")
    # check_expert's own defaults: 10 perturbed flights per lap from ±0.2 m, ±0.5 m/s starts
    cli.add_config_options(ap, CollectConfig(repetitions=10, perturb_pos=0.2, perturb_vel=0.5),
                           ["track", "laps_dir", "repetitions", "perturb_pos", "perturb_vel", "state_source"],
                           help={"repetitions": "perturbed repetitions per lap"})
    cli.add_backend_options(ap)
    return ap


def main(args) -> None:
    with cli.output_dir(args.out):
        r = check_expert(args.out, cli.backend(args), args.repetitions, args.perturb_pos, args.perturb_vel,
                         args.laps, args.track, laps_dir=args.laps_dir, state_source=args.state_source)
    print(summary_table(r["nominal_rows"]))
    print(f"\nunperturbed: {r['nominal_pass']}/{r['nominal_total']} laps through all gates with mean error "
          f"<= {r['criteria']['mean_limit_m']} m and max <= {r['criteria']['max_limit_m']} m "
          f"(mean of means {r['nominal_mean_err_m']:.3f} m, worst max {r['nominal_worst_max_err_m']:.3f} m)")
    print(f"perturbed (±{args.perturb_pos} m, ±{args.perturb_vel} m/s, {args.repetitions} reps): "
          f"{100 * r['perturbed_success']:.1f}% of {r['perturbed_total']} flights passed all gates "
          f"(worst max error {r['perturbed_worst_max_err_m']:.3f} m); MPC failures: {r['mpc_failures']}")
    report = Path(args.out) / "report.json"
    if r["new_flights"] or not holds_json(report, dict):  # a damaged report is written again
        write_text_atomic(report, json.dumps({k: v for k, v in r.items() if k != "nominal_rows"}, indent=1))
        print(f"wrote {report}")
    else:
        print(f"nothing new flown: {report} left as it was")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
