"""A vision controller from a ladder rung and GateNet: the rung's network, its gate input measured
from the camera by GateNet instead of simulated (ours).

The result flies like any controller (bulletrace fly); fly it with the camera at the network's rate
and at the frame size GateNet was trained on (the gate probe renders at 160×120).

Example:
  bulletrace gate-controller --rung runs/ladder/time_loc10v/latest.pt --gate-net runs/gate_probe/gate_net.pt \
      --out runs/gate_loc10v.pt
  bulletrace fly --ckpt runs/gate_loc10v.pt --laps test --width 160 --height 120 --camera-hz 25
  # the gate10 rung's network fed the map localiser's gate centre (simulated measurements, no camera)
  bulletrace gate-controller --rung models/ladder_line_gate10.pt --input gatemap10 --out runs/gate10_on_map.pt
"""

from bulletrace.commands import cli
from bulletrace.control.privileged import PRIVILEGED


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--rung", type=cli.existing_file, required=True, help="a ladder-rung controller checkpoint")
    ap.add_argument("--gate-net", type=cli.existing_file, default=None,
                    help="a GateNet checkpoint (gate_net.pt); none: the input stays simulated (needs --input)")
    ap.add_argument("--input", choices=[k for k in PRIVILEGED if k != "none"], default=None,
                    help="feed the network this input instead of the one it was trained on (same size)")
    ap.add_argument("--out", type=cli.out_file, required=True, help="the controller checkpoint to write")
    cli.add_trust_unsigned(ap, "rung")
    return ap


def main(args) -> None:
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.control.controller import with_gate_net

    if args.gate_net is None and args.input is None:
        raise SystemExit("gate_controller.py: error: give --gate-net, --input, or both")
    print(f"wrote {with_gate_net(args.rung, args.gate_net, args.out, args.input)}")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
