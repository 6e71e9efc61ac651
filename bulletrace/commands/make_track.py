"""Draw a random race track (seeded): N gates along a loop or figure-eight, validated and lap-feasible.

Writes the track file (the format of worlds/flat.yaml) and, with --train/--test, its reference laps.
"""

import dataclasses
from pathlib import Path

from bulletrace.commands import cli
from bulletrace.trajectory import lap_dir
from bulletrace.trajectory.lapsets import MAX_LAPS_PER_SPLIT
from bulletrace.trajectory.track_gen import TrackGenConfig, generate_track, load_track_gen_config, write_track


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--seed", type=cli.seed, default=0, help="track seed")
    ap.add_argument("--config", type=cli.existing_file, default=None,
                    help="generator settings YAML (fields of bulletrace.trajectory.track_gen.TrackGenConfig)")
    ap.add_argument("--gates", type=cli.positive_int, default=None, help="number of gates (overrides --config)")
    ap.add_argument("--shape", choices=("loop", "figure_eight"), default=None, help="path shape (overrides --config)")
    ap.add_argument("--name", type=cli.plain_name("--name"), default=None,
                    help="track name (default random_<shape>_<seed>)")
    ap.add_argument("--out", type=cli.out_file, default=None, help="track YAML path (default runs/tracks/<name>.yaml)")
    ap.add_argument("--force", action="store_true", help="overwrite an existing track file at --out")
    ap.add_argument("--train", type=cli.bounded_int(0, MAX_LAPS_PER_SPLIT, "train"), default=0,
                    help="training laps to write")
    ap.add_argument("--test", type=cli.bounded_int(0, MAX_LAPS_PER_SPLIT, "test"), default=0, help="test laps to write")
    ap.add_argument("--laps-out", type=cli.out_dir, default=None,
                    help="folder for the laps (default: where every tool looks, <out folder>/laps/<out file stem>)")
    return ap


def main(args) -> None:

    cfg = load_track_gen_config(args.config) if args.config else TrackGenConfig()
    overrides = {k: v for k, v in (("n_gates", args.gates), ("shape", args.shape)) if v is not None}
    cfg = dataclasses.replace(cfg, **overrides)
    cfg.validate("command line" if overrides else (args.config or "<defaults>"))
    gen = generate_track(cfg, args.seed, args.name)
    out = Path(args.out) if args.out else Path("runs/tracks") / f"{gen.spec.name}.yaml"
    if out.exists() and not args.force:
        raise ValueError(f"{out}: exists; pass --force to overwrite it, or another --out")
    laps_dir = Path(args.laps_out) if args.laps_out else lap_dir(out)  # the one rule (trajectory.lap_dir)
    write_track(gen, cfg, out, laps_dir, {"train": args.train, "test": args.test})
    r = gen.report
    print(f"{out}: {len(gen.spec.gates)} gates ({cfg.shape}), draw {gen.attempts} of at most {cfg.max_attempts}; "
          f"feasibility lap {gen.lap.meta['lap_time']:.2f} s, thrust max {r.thrust_max:.2f} m/s², "
          f"|ω| max {r.rate_norm_max:.2f} rad/s, frame clearance {r.min_frame_clearance:.2f} m")
    print(f"  (the feasibility lap is {cfg.lap_time_factor:g} × {gen.plan.fastest_lap_time:.2f} s, the fastest lap on "
          f"a quick racing line of {cfg.plan_max_iter} optimiser iterations; make_laps optimises the line fully "
          "and reports its own, usually faster, fastest feasible lap)")
    if args.train or args.test:
        print(f"laps: {laps_dir} ({args.train} train, {args.test} test)")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
