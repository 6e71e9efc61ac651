"""Fly a trained controller (or the MPC expert) in closed loop and report gates passed.

Each flight starts 0.5 s before its reference lap on the lap's straight-line continuation; the
expert flies that lead-in, the network flies the whole lap from its start (before gate 0).
Prints gates, success and lap time per flight and the success rate with its 95 % Wilson
interval; writes under --out: results.json (per flight), config.json (the settings), flights/
(episode files), paths.npz (the flown paths), fpv.mp4 (the first flight, with the controller's
front end drawn on it), top_down.png (flown vs reference path) and, over several laps,
top_down_all.png (every flight). The camera is the one the controller was trained with unless
--width/--height/--camera-hz say otherwise.

Examples:
  bulletrace fly --ckpt runs/dagger_attention/latest.pt            # test_00, 1 flight
  bulletrace fly --ckpt models/attention.pt --laps test --reps 3 --workers 2
  bulletrace fly --ckpt expert --laps train_03
"""

from bulletrace.commands import cli
from bulletrace.evaluation.protocol import EvalConfig
from bulletrace.flights.user_policy import policy_ref

FIELDS = ["track", "laps_dir", "repetitions", "perturb_pos", "perturb_vel", "seed", "width", "height", "camera_hz",
          "state_source"]


def build_parser():
    ap = cli.parser(__doc__)
    who = ap.add_mutually_exclusive_group(required=True)
    who.add_argument("--ckpt",
                     help="controller checkpoint (.pt), a shipped model's name (vision_gatemap, attention, oracle, "
                          "…), or 'expert' for the MPC")
    who.add_argument("--policy", metavar="MODULE:FACTORY",
                     help="your own controller: package.module:factory, a function returning a Policy (imported "
                          "from the current folder too; see bulletrace/flights/user_policy.py)")
    ap.add_argument("--laps", nargs="*", default=None, help="lap names or splits (default: the first lap of --split)")
    ap.add_argument("--split", choices=["train", "test"], default="test", help="split used when --laps is not given")
    camera = "the camera the controller was trained with, else {}"
    cli.add_config_options(ap, EvalConfig(repetitions=1), FIELDS,  # the evaluation protocol's defaults
                           help={"width": "camera image width, px (default: " + camera.format("400") + ")",
                                 "height": "camera image height, px (default: " + camera.format("300") + ")",
                                 "camera_hz": "camera rate, Hz (default: " + camera.format("15") + ")"})
    ap.set_defaults(width=None, height=None, camera_hz=None)
    cli.add_backend_options(ap)
    ap.add_argument("--no-video", action="store_true", help="skip fpv.mp4")
    ap.add_argument("--rerun", type=cli.out_file, default=None, metavar="FILE.rrd",
                    help="also write the first flight as a Rerun recording to scrub through (3-D track, paths, "
                         "pose, FPV with the front end, commands against the expert's; pip install "
                         "'bulletrace[rerun]', open with: rerun FILE.rrd)")
    ap.add_argument("--offline", action="store_true",
                    help="also the command errors against the flying MPC (Tables 2-3), one flight per lap")
    ap.add_argument("--out", type=cli.out_dir, default=None,
                    help="output folder (default runs/fly/<checkpoint folder>_<name>)")
    ap.add_argument("--without", choices=["gates", "odometry"], default=None,
                    help="with --state-source onboard: switch one component of the onboard estimator off (gates: "
                         "no gate detections, the IMU alone; odometry: no IMU, the gate detections alone)")
    cli.add_trust_unsigned(ap, "ckpt")
    return ap


def main(args) -> None:
    if args.without is not None:
        if args.state_source != "onboard":
            raise ValueError(f"--without {args.without}: switches off a part of the onboard estimator, so it needs "
                             f"--state-source onboard (got {args.state_source})")
        args.state_source = f"onboard_without_{args.without}"
    from pathlib import Path

    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.evaluation.fly import fly
    from bulletrace.study.model_cards import resolve_checkpoint

    if args.policy is not None:
        import os
        import sys


        args.ckpt = policy_ref(args.policy)
        if os.getcwd() not in sys.path:  # as python -m does; spawned workers inherit the path
            sys.path.insert(0, os.getcwd())
        name = args.policy.replace(":", "_").replace(".", "_")
    else:
        args.ckpt = resolve_checkpoint(args.ckpt)
        ckpt = Path(args.ckpt)
        name = "expert" if args.ckpt == "expert" else f"{ckpt.parent.name}_{ckpt.stem}"
    out = args.out or str(Path("runs/fly") / name)
    with cli.output_dir(out):
        fly(args.ckpt, out, track=args.track, laps=args.laps, split=args.split, reps=args.repetitions,
            perturb_pos=args.perturb_pos, perturb_vel=args.perturb_vel, seed=args.seed, workers=cli.backend(args),
            width=args.width, height=args.height, camera_hz=args.camera_hz, video=not args.no_video,
            offline=args.offline, laps_dir=args.laps_dir, state_source=args.state_source, rerun=args.rerun)


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
