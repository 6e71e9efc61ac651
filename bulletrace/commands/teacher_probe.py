"""Which teacher can a camera learn from: how well each teacher's labels are predicted from each input.

Relabels the states of an expert collection with the progress-synchronised MPC, fits small MLPs
on the training laps' rows and prints the test R² table (see bulletrace/evaluation/teacher_probe.py).

--student CKPT first flies CKPT on every lap with the expert labelling and taking over beyond 1 m
(the states a student visits) into --data; without it --data is any expert collection.

Examples:
  bulletrace teacher-probe --student models/none.pt --data runs/student_states --out runs/teacher_probe.json
  bulletrace collect --reps 3 --perturb-pos 0.5 --perturb-vel 1.0 --out runs/teacher_data
  bulletrace teacher-probe --data runs/teacher_data
"""

import json

from bulletrace.commands import cli
from bulletrace.files import write_text_atomic


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--data", type=cli.out_dir, required=True,
                    help="episodes with expert labels (bulletrace collect, or made here with --student)")
    ap.add_argument("--student", type=cli.existing_file, default=None,
                    help="a controller checkpoint to fly first, the expert labelling and taking over beyond 1 m")
    ap.add_argument("--reps", type=cli.FIELD_OPTIONS["repetitions"][1], default=2, help="student flights per lap")
    ap.add_argument("--track", default="flat", help="the collection's track")
    ap.add_argument("--seed", type=cli.seed, default=0, help="seed of the student flights and the perception noise")
    ap.add_argument("--fit-seeds", type=cli.seed, nargs="+", default=[0, 1, 2],
                    help="seeds of the MLP fits (the table gives their mean and range)")
    ap.add_argument("--out", type=cli.out_file, default=None, help="also write the result JSON here")
    cli.add_trust_unsigned(ap, "student")
    return ap


def main(args) -> None:
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.evaluation.teacher_probe import collect_rows, markdown, student_states, teacher_table

    if args.student:
        student_states(args.data, args.student, args.track, args.reps, seed=args.seed)
    result = teacher_table(collect_rows(args.data, args.track, args.seed), tuple(args.fit_seeds))
    print(markdown(result))
    if args.out:
        write_text_atomic(args.out, json.dumps(result, indent=1))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
