"""Position probe: how well the attention features (and the map features) locate the drone.

Renders reference poses displaced by up to ±--offset m, fits an MLP from features + the
reference's attitude and velocity to the body-frame offset on the training laps, and reports
R² per axis on the test laps (see bulletrace/evaluation/probe.py). Writes probe.json under --out.

Example:
  python tools/probe_features.py --attention models/attention_net.pt --frames-per-lap 100
"""

import json
from pathlib import Path

from bulletrace.apps import cli


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--attention", type=cli.existing_file, default="models/attention_net.pt",
                    help="attention-net checkpoint")
    ap.add_argument("--frames-per-lap", type=cli.positive_int, default=100, help="displaced frames per lap")
    ap.add_argument("--laps", type=cli.positive_int, default=18, help="laps per split (train fits, test scores)")
    ap.add_argument("--offset", type=cli.positive_float, default=0.8, help="offset range per axis, ± m")
    ap.add_argument("--seed", type=cli.seed, default=0, help="seed of the poses and offsets")
    ap.add_argument("--track", default="flat", help="track name under worlds/ or a YAML path")
    ap.add_argument("--laps-dir", default=None,
                    help="the track's laps folder (default <track dir>/laps/<track file stem>)")
    ap.add_argument("--out", type=cli.out_dir, default="runs/probe", help="output folder")
    return ap


def main(args) -> None:
    from bulletrace.evaluation.probe import ProbeConfig, position_probe
    from bulletrace.tables import table

    cfg = ProbeConfig(frames_per_lap=args.frames_per_lap, offset_m=args.offset, laps_per_split=args.laps,
                      seed=args.seed)
    with cli.output_dir(args.out) as out:
        res = position_probe(args.attention, cfg, track=args.track, laps_dir=args.laps_dir)
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "probe.json").write_text(json.dumps(res, indent=1))
    rows = [{"features": k, "R² x (fwd)": v["test_r2"][0], "R² y (left)": v["test_r2"][1],
             "R² z (up)": v["test_r2"][2], "fit R² y": v["train_r2"][1]} for k, v in res["features"].items()]
    print(table(rows, digits=3))
    print(f"wrote {Path(args.out) / 'probe.json'}")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
