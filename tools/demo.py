"""Fly the demo flight and write the FPV video and plots under runs/demo/."""

import json

from bulletrace import cli
from bulletrace.demo import run_demo


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--out", default="runs/demo", help="output folder")
    ap.add_argument("--track", default="flat", help="track name under worlds/ or a YAML path")
    ap.add_argument("--lap", default="train_00", help="reference lap the expert flies")
    ap.add_argument("--pilot", choices=["expert", "scripted"], default="expert", help="who flies")
    ap.add_argument("--width", type=cli.positive_int, default=400, help="image width, px")
    ap.add_argument("--height", type=cli.positive_int, default=300, help="image height, px")
    ap.add_argument("--camera-hz", type=cli.positive_float, default=15.0, help="camera rate, Hz")
    return ap


def main(args) -> None:
    s = run_demo(args.out, args.track, args.lap, args.pilot, args.width, args.height, args.camera_hz)
    print(json.dumps(s, indent=2, default=float))
    lap_time = f"{s['lap_time_s']:.2f} s" if s["lap_time_s"] else "-"
    print(f"gates passed: {s['gates_passed']}/{s['n_gates']}, collision: {s['collision'] or 'none'}, "
          f"lap time: {lap_time}")
    print(f"wrote {', '.join(s['files'].values())}")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
