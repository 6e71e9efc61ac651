"""Fly the demo flight and write the FPV video and plots under runs/demo/."""

import argparse
import json

from bulletrace.demo import run_demo


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="runs/demo", help="output folder")
    ap.add_argument("--track", default="flat", help="track name under worlds/ or a YAML path")
    ap.add_argument("--lap", default="train_00", help="reference lap the expert flies")
    ap.add_argument("--pilot", choices=["expert", "scripted"], default="expert")
    ap.add_argument("--width", type=int, default=400)
    ap.add_argument("--height", type=int, default=300)
    ap.add_argument("--camera-hz", type=float, default=15.0)
    args = ap.parse_args()
    s = run_demo(args.out, args.track, args.lap, args.pilot, args.width, args.height, args.camera_hz)
    print(json.dumps(s, indent=2, default=float))
    lap_time = f"{s['lap_time_s']:.2f} s" if s["lap_time_s"] else "-"
    print(f"gates passed: {s['gates_passed']}/{s['n_gates']}, collision: {s['collision'] or 'none'}, "
          f"lap time: {lap_time}")
    print(f"wrote {', '.join(s['files'].values())}")


if __name__ == "__main__":
    main()
