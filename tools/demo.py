"""Fly the demo flight and write the FPV video and plots under runs/demo/."""

import argparse
import json

from bulletrace.demo import run_demo


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="runs/demo", help="output folder")
    ap.add_argument("--track", default="flat", help="track name under worlds/ or a YAML path")
    ap.add_argument("--width", type=int, default=400)
    ap.add_argument("--height", type=int, default=300)
    ap.add_argument("--camera-hz", type=float, default=15.0)
    args = ap.parse_args()
    summary = run_demo(args.out, args.track, args.width, args.height, args.camera_hz)
    print(json.dumps(summary, indent=2))
    print(f"wrote {', '.join(summary['files'].values())}")


if __name__ == "__main__":
    main()
