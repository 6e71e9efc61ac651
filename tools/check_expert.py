"""Check that the MPC expert flies every reference lap: unperturbed, and 10× from perturbed starts.

Prints the per-lap table and the verdict; episodes are kept under --out (resumable).
"""

import argparse
import json
from pathlib import Path

from bulletrace.collect import check_expert, summary_table
from bulletrace.parallel import default_workers


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="runs/expert_check")
    ap.add_argument("--track", default="flat")
    ap.add_argument("--laps", nargs="*", default=[])
    ap.add_argument("--reps", type=int, default=10)
    ap.add_argument("--perturb-pos", type=float, default=0.2)
    ap.add_argument("--perturb-vel", type=float, default=0.5)
    ap.add_argument("--workers", type=int, default=default_workers())
    args = ap.parse_args()
    r = check_expert(args.out, args.workers, args.reps, args.perturb_pos, args.perturb_vel, args.laps, args.track)
    print(summary_table(r["nominal_rows"]))
    print(f"\nunperturbed: {r['nominal_pass']}/{r['nominal_total']} laps through all gates with mean error "
          f"<= {r['criteria']['mean_limit_m']} m and max <= {r['criteria']['max_limit_m']} m "
          f"(mean of means {r['nominal_mean_err_m']:.3f} m, worst max {r['nominal_worst_max_err_m']:.3f} m)")
    print(f"perturbed (±{args.perturb_pos} m, ±{args.perturb_vel} m/s, {args.reps} reps): "
          f"{100 * r['perturbed_success']:.1f}% of {r['perturbed_total']} flights passed all gates "
          f"(worst max error {r['perturbed_worst_max_err_m']:.3f} m); MPC failures: {r['mpc_failures']}")
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "report.json").write_text(json.dumps({k: v for k, v in r.items() if k != "nominal_rows"},
                                                           indent=1))


if __name__ == "__main__":
    main()
