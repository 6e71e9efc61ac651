"""Fly a trained controller (or the MPC expert) in closed loop and report gates passed.

Each flight starts 0.5 s before its reference lap on the lap's straight-line continuation; the
expert flies that lead-in, the network flies the whole lap from its start (before gate 0).
Prints gates, success and lap time per flight and the success rate with its 95 % Wilson
interval; writes under --out: results.json (per flight), fpv.mp4 (the first flight, with the
controller's front end drawn on it) and top_down.png (flown vs reference paths).

Examples:
  python tools/fly.py --ckpt runs/dagger_attention/latest.pt            # test_00, 1 flight
  python tools/fly.py --ckpt models/attention.pt --laps test --reps 3 --workers 2
  python tools/fly.py --ckpt expert --laps train_03
"""

from bulletrace import cli
from bulletrace.parallel import default_workers


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--ckpt", required=True, help="controller checkpoint (.pt), or 'expert' for the MPC")
    ap.add_argument("--track", default="flat", help="track name under worlds/ or a YAML path")
    ap.add_argument("--laps-dir", default=None,
                    help="the track's laps folder (default <track dir>/laps/<track file stem>)")
    ap.add_argument("--laps", nargs="*", default=None, help="lap names or splits (default: the first lap of --split)")
    ap.add_argument("--split", choices=["train", "test"], default="test", help="split used when --laps is not given")
    ap.add_argument("--reps", type=cli.positive_int, default=1, help="repetitions per lap")
    ap.add_argument("--perturb-pos", type=cli.nonneg_float, default=0.2, help="m, uniform ± start position noise")
    ap.add_argument("--perturb-vel", type=cli.nonneg_float, default=0.5, help="m/s, uniform ± start velocity noise")
    ap.add_argument("--seed", type=cli.seed, default=0, help="evaluation seed")
    ap.add_argument("--workers", type=cli.positive_int, default=default_workers(), help="worker processes")
    ap.add_argument("--width", type=cli.positive_int, default=400, help="camera width, px")
    ap.add_argument("--height", type=cli.positive_int, default=300, help="camera height, px")
    ap.add_argument("--camera-hz", type=cli.positive_float, default=15.0, help="camera rate, Hz")
    ap.add_argument("--no-video", action="store_true", help="skip fpv.mp4")
    ap.add_argument("--offline", action="store_true",
                    help="also the command errors against the flying MPC (Tables 2-3), one flight per lap")
    ap.add_argument("--out", default=None, help="output folder (default runs/fly/<checkpoint folder>_<name>)")
    return ap


def main(args) -> None:
    from pathlib import Path

    from bulletrace.fly import fly

    ckpt = Path(args.ckpt)
    out = args.out or str(Path("runs/fly") / ("expert" if args.ckpt == "expert" else f"{ckpt.parent.name}_{ckpt.stem}"))
    if args.ckpt != "expert" and not Path(args.ckpt).is_file():
        raise FileNotFoundError(f"--ckpt {args.ckpt}: no such file (a controller checkpoint .pt, or 'expert')")
    with cli.output_dir(out):
        fly(args.ckpt, out, track=args.track, laps=args.laps, split=args.split, reps=args.reps,
            perturb_pos=args.perturb_pos, perturb_vel=args.perturb_vel, seed=args.seed, workers=args.workers,
            width=args.width, height=args.height, camera_hz=args.camera_hz, video=not args.no_video,
            offline=args.offline, laps_dir=args.laps_dir)


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
