"""Train the attention prediction network on a replayed-lap dataset (frames + gaze).

Make the data first:
  bulletrace collect --mode replay --camera --gaze --camera-hz 20 --out runs/attention_data
Then:
  bulletrace train-attention --preset cpu            # this 2-core machine, under an hour
  bulletrace train-attention --preset paper --device cuda
Checkpoints (last.pt, best.pt) and history.json go to --out; --resume continues an interrupted run.
"""

import json

from bulletrace.commands import cli
from bulletrace.vision.attention.train import PRESETS, preset, train_attention


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--data", default="runs/attention_data", help="episode dataset folder")
    ap.add_argument("--out", type=cli.out_dir, default="runs/attention", help="checkpoint folder")
    ap.add_argument("--preset", choices=sorted(PRESETS), default="cpu", help="training preset")
    ap.add_argument("--epochs", type=cli.positive_int, help="override the preset's epochs")
    ap.add_argument("--batch-size", type=cli.positive_int, help="override the preset's batch size")
    ap.add_argument("--lr", type=cli.positive_float, help="override the preset's learning rate")
    ap.add_argument("--subset", type=cli.fraction, help="fraction of frames used")
    ap.add_argument("--stride", type=cli.positive_int, help="keep every k-th frame")
    ap.add_argument("--pretrained", type=cli.existing_file,
                    help="torchvision ResNet-18 ImageNet state dict (.pth) on local disk")
    ap.add_argument("--device", choices=["cpu", "cuda"], help="cpu or cuda")
    ap.add_argument("--threads", type=cli.positive_int, help="torch CPU threads")
    ap.add_argument("--no-augment", action="store_true", help="train without augmentation")
    ap.add_argument("--seed", type=cli.seed, help="training seed")
    ap.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    return ap


def main(args) -> None:
    overrides = {"out_dir": args.out, "data": args.data}
    for key, value in (("epochs", args.epochs), ("batch_size", args.batch_size), ("lr", args.lr),
                       ("subset_fraction", args.subset), ("frame_stride", args.stride),
                       ("pretrained", args.pretrained), ("device", args.device), ("num_threads", args.threads),
                       ("seed", args.seed)):
        if value is not None:
            overrides[key] = value
    if args.no_augment:
        overrides["augment"] = False
    with cli.output_dir(args.out):
        result = train_attention(preset(args.preset, **overrides), resume=args.resume)
    print(json.dumps({k: v for k, v in result.items() if k != "history"}, indent=1, default=str))


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
