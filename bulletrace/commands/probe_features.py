"""Position probe: how well the attention features (and the map features) locate the drone.

Renders reference poses displaced by up to ±--offset m, fits an MLP from features + the
reference's attitude and velocity to the body-frame offset on the training laps, and reports
R² per axis on the test laps (see bulletrace/evaluation/probe.py). Writes probe.json under --out.

Then the gate probe (what the privileged ladder asks of perception): how well each feature set,
and GateNet trained on the frames' pixels (the ceiling), measures the next gate's centre, as
relative range and bearing errors on the test laps (gate10 = 10 % and 2° RMS). Writes
gate_probe.json and gate_net.pt (the trained GateNet) under --out; --no-gate skips it.

--score GATE_NET scores an existing GateNet instead (no training): its errors on fresh test-lap frames
rendered at --width x --height (gate_score.json under --out).

Examples:
  bulletrace probe-features --attention models/attention_net.pt --frames-per-lap 100
  bulletrace probe-features --score runs/gate_probe_v4/gate_net.pt --width 200 --height 150 \
      --laps 8 --frames-per-lap 60 --lead-s 0.5 --seed 5
"""

import json
from pathlib import Path

from bulletrace.commands import cli
from bulletrace.files import write_text_atomic
from bulletrace.flights.laps import select_laps
from bulletrace.tables import table


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--attention", type=cli.shipped_or_file, default="attention_net",
                    help="attention-net checkpoint")
    ap.add_argument("--frames-per-lap", type=cli.positive_int, default=100, help="displaced frames per lap")
    ap.add_argument("--laps", type=cli.positive_int, default=18, help="laps per split (train fits, test scores)")
    ap.add_argument("--offset", type=cli.positive_float, default=0.8, help="offset range per axis, ± m")
    ap.add_argument("--lead-s", type=cli.nonneg_float, default=0.0,
                    help="s: also sample the reference this long before each lap (the flights' lead-in, 0.5 s)")
    ap.add_argument("--extra-tracks", nargs="+", type=cli.existing_file, default=[], metavar="YAML",
                    help="tracks whose training laps' frames join the training frames (scored on --track's test laps)")
    ap.add_argument("--flights", nargs="+", type=cli.existing_dir, default=[], metavar="EVAL_DIR",
                    help="evaluation folders (fly --out) whose training-lap flights' states join the training "
                         "frames: GateNet on the states its controller visits")
    ap.add_argument("--tilt", type=cli.nonneg_float, default=0.0,
                    help="°: turn each pose's attitude by a random rotation of up to this per body axis")
    ap.add_argument("--seed", type=cli.seed, default=0, help="seed of the poses and offsets")
    ap.add_argument("--track", default="flat", help="track name under worlds/ or a YAML path")
    ap.add_argument("--laps-dir", default=None,
                    help="the track's laps folder (default <track dir>/laps/<track file stem>)")
    ap.add_argument("--no-gate", action="store_true", help="skip the gate probe")
    ap.add_argument("--gate-only", action="store_true",
                    help="only the gate probe, on frames rendered at --width x --height without the attention "
                         "features (context and GateNet; minutes instead of most of an hour)")
    ap.add_argument("--width", type=cli.FIELD_OPTIONS["width"][1], default=400, help="rendered frame width, px")
    ap.add_argument("--height", type=cli.FIELD_OPTIONS["height"][1], default=300, help="rendered frame height, px")
    ap.add_argument("--cnn-epochs", type=cli.positive_int, default=40, help="GateNet training epochs")
    ap.add_argument("--out-of-view-weight", type=cli.nonneg_float, default=1.0,
                    help="GateNet's loss weight on frames whose next gate is out of the image (1: as the others)")
    ap.add_argument("--gate-hw", type=cli.positive_int, nargs=2, default=[60, 80], metavar=("H", "W"),
                    help="GateNet's input size, px (the rendered frames are area-resized to it)")
    ap.add_argument("--score", type=cli.existing_file, default=None, metavar="GATE_NET",
                    help="score this GateNet on fresh test frames at --width x --height instead of training one")
    ap.add_argument("--out", type=cli.out_dir, default="runs/probe", help="output folder")
    cli.add_trust_unsigned(ap, "attention")
    return ap


def main(args) -> None:
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.evaluation.probe import (
        ProbeConfig,
        add_frames,
        flight_frames,
        gate_probe,
        position_probe,
        probe_frames,
    )

    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.vision.gate_net import save_gate_net

    if args.gate_only and args.no_gate:
        raise ValueError("--gate-only and --no-gate: choose one")
    if args.score is not None:
        _score(args)
        return
    cfg = ProbeConfig(frames_per_lap=args.frames_per_lap, offset_m=args.offset, laps_per_split=args.laps,
                      seed=args.seed, width=args.width, height=args.height, gate_hw=tuple(args.gate_hw),
                      lead_s=args.lead_s, tilt_deg=args.tilt)
    with cli.output_dir(args.out) as out:
        Path(out).mkdir(parents=True, exist_ok=True)
        attention = None if args.gate_only else args.attention
        data = probe_frames(attention, cfg, args.track, laps_dir=args.laps_dir)
        for extra in args.extra_tracks:  # more training frames: every training lap of another track

            names = [Path(e["file"]).stem for e in select_laps(extra, ["train"])]
            add_frames(data, probe_frames(attention, cfg, extra, laps={"train": names})["train"])
        if args.flights:
            if not args.gate_only:
                raise ValueError("--flights: needs --gate-only (flown states have no attention features here)")
            add_frames(data, flight_frames(args.flights, cfg, args.track, "train"))
        if not args.gate_only:
            res = position_probe(args.attention, cfg, data=data)
            write_text_atomic(Path(out) / "probe.json", json.dumps(res, indent=1))
            rows = [{"features": k, "R² x (fwd)": v["test_r2"][0], "R² y (left)": v["test_r2"][1],
                     "R² z (up)": v["test_r2"][2], "fit R² y": v["train_r2"][1]} for k, v in res["features"].items()]
            print(table(rows, digits=3))
        if not args.no_gate:
            gate = gate_probe(data, cfg, args.cnn_epochs, out_of_view_weight=args.out_of_view_weight)
            save_gate_net(Path(out) / "gate_net.pt", gate.pop("gate_net"), {"probe": cfg.__dict__})
            write_text_atomic(Path(out) / "gate_probe.json", json.dumps(gate, indent=1))
            rows = [{"features": k, "range RMS": v["all"]["range_rms"], "bearing RMS °": v["all"]["bearing_rms_deg"],
                     "range RMS (in view)": v["visible"]["range_rms"],
                     "bearing RMS ° (in view)": v["visible"]["bearing_rms_deg"]} for k, v in gate["features"].items()]
            print(table(rows, digits=3))
            print(f"gate in view in {100 * gate['visible_share']['test']:.0f} % of the test frames")
    print(f"wrote under {args.out}: " + ", ".join((["probe.json"] if not args.gate_only else [])
                                                 + ([] if args.no_gate else ["gate_probe.json", "gate_net.pt"])))


def _score(args) -> None:
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.evaluation.probe import ProbeConfig, score_gate_net

    cfg = ProbeConfig(frames_per_lap=args.frames_per_lap, offset_m=args.offset, laps_per_split=args.laps,
                      seed=args.seed, width=args.width, height=args.height, lead_s=args.lead_s, tilt_deg=args.tilt)
    res = score_gate_net(args.score, cfg, args.track, args.laps_dir)
    with cli.output_dir(args.out) as out:
        Path(out).mkdir(parents=True, exist_ok=True)
        write_text_atomic(Path(out) / "gate_score.json", json.dumps(res, indent=1))
    rows = [{"frames": k, "n": v["n"], "range median": v["range_median_abs"],
             "bearing median °": v["bearing_median_deg"], "range RMS": v["range_rms"],
             "bearing RMS °": v["bearing_rms_deg"]}
            for k, v in (("all", res["all"]), ("in view", res["visible"])) if v is not None]
    print(table(rows, digits=3))
    print(f"GateNet {args.score} on {args.width}x{args.height} renders; wrote {args.out}/gate_score.json")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
