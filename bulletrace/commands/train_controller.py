"""Train a DDA controller by DAgger against the MPC expert (resumable: run it again to continue).

Branches: tracks (feature tracks), attention (attention features; needs --attention),
image (stacked RGB frames), none (state and reference only: the blind ablation).
Presets: cpu (this 2-core machine, about 30 min), cpu-fast (ours: cpu with each camera at the
size its front end reads and the attention encoder in 8 bits; tracks and attention in about half
the time, RGB with --train-precision bfloat16 too on a CPU with native bfloat16), paper (the
paper's schedule and resolution, for a GPU machine), tiny (a smoke run). Writes under --out: latest.pt (the controller),
round_<r>.pt, log.json and log.png (per round: flights, dropped, share of ticks flown by the
network, gates, samples, train/validation loss), flights/ (the aggregated data).

Examples:
  bulletrace train-controller --branch tracks
  bulletrace train-controller --branch attention --attention runs/attention/best.pt
  bulletrace fly --ckpt runs/dagger_tracks/latest.pt
"""

from typing import Any

from bulletrace.commands import cli
from bulletrace.config import MAX_RANDOM_TRACKS
from bulletrace.control.dda import PRECISIONS
from bulletrace.control.privileged import PRIVILEGED
from bulletrace.control.teachers import TEACHERS
from bulletrace.learning.dagger_config import PRESETS, DaggerConfig
from bulletrace.tables import table
from bulletrace.vision.inference import RUNTIMES


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--branch", choices=["tracks", "attention", "image", "none"], required=True,
                    help="visual branch of the controller")
    ap.add_argument("--preset", choices=list(PRESETS), default="cpu",
                    help="schedule and sizes (cpu-fast, ours: cpu with each camera at the size its front end "
                         "reads and the attention encoder in 8 bits; a new row, not a faster copy of cpu; "
                         "docs/bench.md)")
    ap.add_argument("--attention", type=cli.existing_file, default=None,
                    help="attention-net checkpoint (the attention branch)")
    ap.add_argument("--attention-features", choices=["encoder", "map"], default="encoder",
                    help="attention branch input: encoder (the paper's 475 layer2 features) or map "
                         "(the pooled predicted map and its soft-argmax, 479; ours)")
    ap.add_argument("--attention-runtime", choices=list(RUNTIMES), default=None,
                    help="where the attention encoder runs in the flights, and later in the trained controller's: "
                         "auto (ONNX Runtime float32 when installed), or onnxruntime-int8 (ours: 8 bits, ~1 %% off "
                         "float32's features, 1.7-3x faster; docs/bench.md); none given: the preset's (auto; "
                         "onnxruntime-int8 in cpu-fast)")
    ap.add_argument("--position-input", action="store_true",
                    help="the oracle ablation (ours): the state branch also sees the position error to the "
                         "reference")
    ap.add_argument("--privileged", choices=list(PRIVILEGED), default="none",
                    help="a rung of the perception ladder (ours): the next gate's simulated measurement joins the "
                         "state branch (bulletrace/control/privileged.py; with a visual branch: the comparison of "
                         "front ends with a gate input); none: nothing")
    ap.add_argument("--gate-net", type=cli.existing_file, default=None,
                    help="a GateNet checkpoint (bulletrace probe-features): the rung's gate input is measured from the "
                         "camera by it in every flight (frames at the size it was trained on, at the network's rate); "
                         "needs --privileged")
    ap.add_argument("--teacher", choices=list(TEACHERS), default="time",
                    help="what the expert tracks when it labels: time (the paper's time-indexed reference) or "
                         "line (ours: the racing line fixed to the gates, from the drone's progress)")
    cli.add_config_options(ap, DaggerConfig(), ["track", "laps_dir", "seed", "state_source"])
    for name in ("width", "height", "camera_hz"):  # the shared options' checks, the preset's values by default
        flag, kind, what = cli.FIELD_OPTIONS[name]
        ap.add_argument(flag, type=kind, default=None, help=f"{what}; none given: the preset's")
    ap.add_argument("--rounds", type=cli.bounded_int(1, 100, "rounds"), default=None,
                    help="DAgger rounds (each with the preset's flights and epochs per round; none given: the "
                         "preset's)")
    ap.add_argument("--epochs", type=cli.positive_int, default=None,
                    help="training epochs in every round (a cut recipe is a new row; none given: the preset's)")
    ap.add_argument("--samples-per-epoch", type=cli.positive_int, default=None,
                    help="samples drawn for each epoch (none given: the preset's cap for the branch)")
    ap.add_argument("--val-samples-per-epoch", type=cli.nonneg_int, default=None,
                    help="validation samples scored after each epoch but a round's last (a fixed random subset "
                         "per round; 0: every one; the last epoch scores every one; none given: 1024, the default)")
    ap.add_argument("--train-precision", choices=list(PRECISIONS), default="float32",
                    help="the training step's arithmetic: float32, or bfloat16 (ours, --branch image only: its "
                         "full-resolution convolutions in bfloat16 under torch.autocast, weights, optimiser and "
                         "the rest in float32; on a CPU with native bfloat16 its steps ~1.45x faster, a round's "
                         "training ~1.3x; ~9x slower on one without, which the run then says in one line; "
                         "docs/bench.md)")
    ap.add_argument("--takeover", type=cli.nonneg_float, default=0.0,
                    help="m: the position takeover (ours; how models/oracle.pt was trained): the expert takes over "
                         "beyond this error to the reference, until back within half of it, with the threshold "
                         "widened by 2 per round; 0: the paper's mixing rule alone")
    ap.add_argument("--random-tracks", type=cli.bounded_int(0, MAX_RANDOM_TRACKS, "random_tracks"), default=0,
                    help="also fly the training laps of this many random tracks (seeds from --random-seed, made "
                         "under <out>/tracks with 2 training laps each; ours: the generalisation study)")
    ap.add_argument("--random-seed", type=cli.seed, default=10000,
                    help="first random-track seed (keep clear of the evaluation's, which start at 0)")
    cli.add_backend_options(ap, "DAgger rollout workers")
    ap.add_argument("--out", type=cli.out_dir, default=None, help="run folder (default runs/dagger_<branch>)")
    cli.add_trust_unsigned(ap, "attention")
    return ap


def _net_overrides(args) -> dict[str, Any]:
    """The controller network's settings the options change from the preset's."""
    net: dict[str, Any] = {}
    for flag, value, default in (("--attention-features", args.attention_features, "encoder"),
                                 ("--attention-runtime", args.attention_runtime, None)):
        if value != default and args.branch != "attention":
            raise ValueError(f"{flag}: only for --branch attention")
    if args.attention_features != "encoder":
        net.update(attention_features=args.attention_features, attention_dim=479)
    if args.attention_runtime is not None:
        net["attention_runtime"] = args.attention_runtime
    if args.position_input:
        net["position_input"] = True
    if args.privileged != "none":
        net["privileged"] = args.privileged
    return net


def _schedule_overrides(args) -> dict[str, Any]:
    """The training schedule's fields the options change from the preset's: rounds (each with the
    preset's last round's flights and epochs), epochs per round, samples per epoch.
    """
    per = PRESETS[args.preset]
    out: dict[str, Any] = {}
    if args.rounds is not None:
        out.update(rollouts=[per["rollouts"][-1]] * args.rounds, epochs=[per["epochs"][-1]] * args.rounds)
    if args.epochs is not None:
        out["epochs"] = [args.epochs] * len(out.get("rollouts", per["rollouts"]))
    if args.samples_per_epoch is not None:
        out["max_samples_per_epoch"] = args.samples_per_epoch
    if args.val_samples_per_epoch is not None:
        out["val_samples_per_epoch"] = args.val_samples_per_epoch
    return out


def main(args) -> None:
    import json

    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.learning.dagger import train_dagger
    from bulletrace.learning.dagger_config import preset_config, takeover_settings

    extra: dict[str, Any] = {"net": _net_overrides(args)}
    if args.teacher != "time":
        extra["teacher"] = args.teacher
    if args.train_precision != "float32":
        extra["train_precision"] = args.train_precision
    if args.gate_net is not None:
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.vision.gate_net import camera_settings

        if args.privileged == "none":
            raise ValueError("--gate-net: needs --privileged (the rung whose gate input GateNet measures)")
        extra.update(gate_net=args.gate_net, **camera_settings(args.gate_net))
        if any(v is not None for v in (args.width, args.height, args.camera_hz)):
            raise ValueError("--gate-net sets the camera (the frames it was trained on): leave out --width, "
                             "--height and --camera-hz")
    extra.update({k: v for k, v in (("width", args.width), ("height", args.height), ("camera_hz", args.camera_hz))
                  if v is not None})
    if args.laps_dir is not None:
        extra["laps_dir"] = args.laps_dir
    extra.update(takeover_settings(args.takeover))
    if args.state_source != "ground_truth":
        extra["state_source"] = args.state_source
    out = args.out or f"runs/dagger_{args.branch}"
    if args.random_tracks:
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.evaluation.generalisation import make_random_tracks

        made = make_random_tracks(f"{out}/tracks", args.random_tracks, args.random_seed, splits={"train": 2})
        extra["extra_tracks"] = [r["path"] for r in made if r["generated"]]
        print(f"random tracks: {len(extra['extra_tracks'])} of {len(made)} seeds gave a feasible track "
              f"(under {out}/tracks)")
        if not extra["extra_tracks"]:
            raise ValueError(f"--random-tracks {args.random_tracks}: no seed from {args.random_seed} gave a "
                             "feasible track; try another --random-seed")
    extra.update(_schedule_overrides(args))
    cfg = preset_config(args.preset, args.branch, attention=args.attention, track=args.track, seed=args.seed,
                        **extra)
    with cli.output_dir(out):
        log = train_dagger(cfg, out, workers=cli.backend(args))
    rows = [{k: v for k, v in r.items() if k != "epochs"} for r in log["rounds"]]

    print(table(rows, ["round", "rollouts", "dropped", "network_share", "gates_mean", "success", "samples_train",
                       "train_loss", "val_loss", "fly_s", "train_s"]))
    print(f"controller: {out}/latest.pt  (log: {out}/log.json, {out}/log.png); total {log['wall_s'] / 60:.1f} min")
    print(json.dumps({"wall_s": log["wall_s"]}))


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
