"""Fly the demo and write the FPV video and plots under runs/demo/.

By default the shipped vision controller (models/vision_gatemap.pt: GateNet and the map
localiser on its camera, ours) and the MPC expert fly the same test lap: versus.mp4 shows both
FPV views side by side, top_down.png both paths, and the terminal gates and lap time of each.
--pilot expert or scripted flies one demo flight alone (fpv.mp4 with feature tracks and
modelled gaze drawn, top_down.png, tracking_error.png).
"""


from bulletrace.commands import cli
from bulletrace.evaluation.demo import run_demo
from bulletrace.evaluation.protocol import EvalConfig
from bulletrace.files import check_output_path


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--out", type=cli.out_dir, default="runs/demo", help="output folder")
    cli.add_config_options(ap, EvalConfig(), ["track", "laps_dir"])
    ap.add_argument("--lap", type=cli.plain_name("--lap"), default=None,
                    help="reference lap (default: test_00 for versus, train_00 else)")
    ap.add_argument("--pilot", choices=["versus", "expert", "scripted"], default="versus",
                    help="versus: --ckpt and the expert side by side; expert or scripted: one flight")
    ap.add_argument("--ckpt", type=cli.shipped_or_file, default="vision_gatemap",
                    help="controller checkpoint of the versus demo")
    camera = "the camera the controller was trained with, else {}"
    cli.add_config_options(ap, EvalConfig(), ["width", "height", "camera_hz"],
                           help={"width": "camera image width, px (default: " + camera.format("400") + ")",
                                 "height": "camera image height, px (default: " + camera.format("300") + ")",
                                 "camera_hz": "camera rate, Hz (default: " + camera.format("15") + ")"})
    ap.set_defaults(width=None, height=None, camera_hz=None)
    ap.add_argument("--rerun", nargs="?", const="", default=None, metavar="FILE.rrd",
                    help="also write a Rerun recording of the (controller's) flight to scrub through (default "
                         "<out>/flight.rrd; pip install 'bulletrace[rerun]', open with: rerun FILE.rrd)")
    cli.add_trust_unsigned(ap, "ckpt")
    return ap


def main(args) -> None:
    with cli.output_dir(args.out):
        _main(args)


def _main(args) -> None:
    from pathlib import Path

    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.evaluation.fly import DEFAULT_CAMERA
    from bulletrace.evaluation.versus import VERSUS_LEGEND

    rerun = None if args.rerun is None else args.rerun or str(Path(args.out) / "flight.rrd")
    if rerun is not None:
        check_output_path(rerun, "file")
    if args.pilot == "versus":
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.evaluation.versus import run_versus, versus_table

        s = run_versus(args.ckpt, args.out, args.track, args.lap or "test_00", args.width, args.height,
                       args.camera_hz, laps_dir=args.laps_dir, rerun=rerun)
        print(versus_table(s))
        print(VERSUS_LEGEND)
        print(f"wrote {', '.join(s['files'].values())}")
        return
    w = args.width if args.width is not None else DEFAULT_CAMERA[0]
    h = args.height if args.height is not None else DEFAULT_CAMERA[1]
    hz = args.camera_hz if args.camera_hz is not None else DEFAULT_CAMERA[2]
    s = run_demo(args.out, args.track, args.lap or "train_00", args.pilot, w, h, hz, laps_dir=args.laps_dir,
                 rerun=rerun)
    lap_time = f"{s['lap_time_s']:.2f} s" if s["lap_time_s"] else "-"
    print(f"gates passed: {s['gates_passed']}/{s['n_gates']}, collision: {s['collision'] or 'none'}, "
          f"lap time: {lap_time}")
    print(f"wrote {', '.join(s['files'].values())}")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
