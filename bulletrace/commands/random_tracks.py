"""Fly the MPC expert (or a controller) on random tracks no one trained on: one test lap each.

Draws tracks from seeds --seed .. --seed + n - 1 (bulletrace/trajectory/track_gen.py), writes them and
their laps under --out/tracks/, evaluates each (resumable) and writes --out/results.json with
the success rate over the tracks and its 95 % Wilson interval.

Example:
  bulletrace random-tracks --n 50 --out runs/random_tracks
"""

from bulletrace.commands import cli
from bulletrace.config import MAX_RANDOM_TRACKS


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--n", type=cli.bounded_int(1, MAX_RANDOM_TRACKS, "n"), default=50, help="random tracks")
    ap.add_argument("--seed", type=cli.seed, default=0, help="first track seed")
    ap.add_argument("--ckpt", type=cli.shipped_or_file, default="expert",
                    help="'expert', a controller checkpoint, or a shipped model's name")
    ap.add_argument("--shape", choices=["loop", "figure_eight"], default="loop", help="track shape")
    ap.add_argument("--gates", type=cli.positive_int, default=10, help="gates per track")
    ap.add_argument("--reps", type=cli.FIELD_OPTIONS["repetitions"][1], default=1, help="flights per track")
    cli.add_backend_options(ap, "flight workers per track")
    ap.add_argument("--out", type=cli.out_dir, default="runs/random_tracks", help="output folder")
    cli.add_trust_unsigned(ap, "ckpt")
    return ap


def main(args) -> None:
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.control.controller import trained_camera
    from bulletrace.evaluation.generalisation import fly_random_tracks

    w, h, hz = trained_camera(args.ckpt, 400, 300, 15.0)  # a GateNet or tracks controller: its training's camera
    with cli.output_dir(args.out):
        s = fly_random_tracks(args.out, args.n, args.seed, args.ckpt, args.shape, args.gates, args.reps,
                              cli.backend(args), size=(w, h), camera_hz=hz)
    lo, hi = s["ci95"]
    print(f"{s['checkpoint']}: {s['successes']}/{s['flights']} flights succeeded on {s['generated']} of "
          f"{s['tracks']} tracks = {100 * (s['success_rate'] or 0):.0f} % (95 % Wilson [{100 * lo:.0f}, "
          f"{100 * hi:.0f}] %), {100 * (s['gates_fraction'] or 0):.0f} % of gates passed")
    print(f"wrote {args.out}/results.json")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
