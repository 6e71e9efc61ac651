"""Evaluate an attention checkpoint on the test laps: the paper's Table 1 (model, mean-map and
shuffled baselines; KL, CC, NSS, SIM, AUC-Judd) as Markdown + JSON, and a Fig-4-style PNG.
"""

from pathlib import Path

from bulletrace.commands import cli
from bulletrace.vision.attention.evaluate import evaluate_attention, format_table, plot_examples, save_results


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--ckpt", type=cli.existing_file, default="runs/attention/best.pt", help="attention checkpoint")
    ap.add_argument("--data", default="runs/attention_data", help="episode dataset with the test laps")
    ap.add_argument("--out", type=cli.out_dir, default=None, help="output folder (default: the checkpoint's folder)")
    ap.add_argument("--stride", type=cli.positive_int, default=1, help="evaluate every k-th test frame")
    ap.add_argument("--device", choices=["cpu", "cuda"], default="cpu", help="torch device")
    ap.add_argument("--examples", type=cli.positive_int, default=8, help="frames in the example figure")
    cli.add_trust_unsigned(ap, "ckpt")
    return ap


def main(args) -> None:
    out = Path(args.out or Path(args.ckpt).parent)
    results = evaluate_attention(args.ckpt, args.data, frame_stride=args.stride, device=args.device, progress=True)
    md, js = save_results(results, out / "table1")
    png = plot_examples(args.ckpt, args.data, out / "examples.png", n=args.examples, device=args.device)
    print(format_table(results))
    print(f"wrote {md}, {js}, {png}")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
