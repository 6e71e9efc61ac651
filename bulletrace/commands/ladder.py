"""The privileged ladder: which information, measured how well, lets a state-only network imitate a teacher.

Trains each rung (a blind DDA network with one privileged gate input, by DAgger exactly as
models/oracle.pt) under --out/<teacher>_<input> (resumable), flies it on the training and test
laps and writes --out/ladder.md (the table "what perception must deliver") and ladder.json.
Inputs (bulletrace/control/privileged.py): gate, gate10, gate30 (the next gate's centre in the
body frame; range 10 / 30 % and direction 2 / 5° of noise), bearing, bearing3, loc10, loc30
(p - p_ref from the map and that noisy measurement), none, p_err (the oracle).
Teachers (bulletrace/control/teachers.py): time (the paper's), line (ours).

Examples:
  bulletrace ladder --rungs line:gate10 time:loc10 --out runs/ladder
  bulletrace ladder --rungs line:gate line:none --reps 3 --workers 2
"""

from bulletrace.commands import cli


def rung(text: str):
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.evaluation.ladder import Rung

    try:
        return Rung.parse(text)
    except ValueError as e:
        import argparse

        raise argparse.ArgumentTypeError(str(e)) from None


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--rungs", type=rung, nargs="+", required=True, help="teacher:input pairs")
    ap.add_argument("--reps", type=cli.FIELD_OPTIONS["repetitions"][1], default=1,
                    help="evaluation flights per lap (18 training and 18 test laps)")
    ap.add_argument("--eval-seed", type=cli.seed, default=7, help="seed of the evaluation flights")
    ap.add_argument("--track", default="flat", help="track name under worlds/ or a YAML path")
    ap.add_argument("--preset", choices=["cpu", "tiny"], default="cpu", help="DAgger schedule (tiny: a smoke run)")
    cli.add_backend_options(ap, "rollout workers")
    ap.add_argument("--out", type=cli.out_dir, default="runs/ladder", help="ladder folder")
    return ap


def main(args) -> None:
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.evaluation.ladder import markdown, run_ladder

    with cli.output_dir(args.out):
        rows = run_ladder(args.rungs, args.out, cli.backend(args), args.reps, args.eval_seed, args.track, args.preset)
    print(markdown(rows))
    print(f"wrote {args.out}/ladder.md, {args.out}/ladder.json")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
