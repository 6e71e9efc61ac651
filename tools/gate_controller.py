"""A vision controller from a ladder rung and GateNet: the rung's network, its gate input measured
from the camera by GateNet instead of simulated (ours, issue 19).

The result flies like any controller (tools/fly.py); fly it with the camera at the network's rate
and at the frame size GateNet was trained on (the gate probe renders at 160×120).

Example:
  python tools/gate_controller.py --rung runs/ladder/time_loc10v/latest.pt --gate-net runs/gate_probe/gate_net.pt \
      --out runs/gate_loc10v.pt
  python tools/fly.py --ckpt runs/gate_loc10v.pt --laps test --width 160 --height 120 --camera-hz 25
"""

from bulletrace.apps import cli


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--rung", type=cli.existing_file, required=True, help="a ladder-rung controller checkpoint")
    ap.add_argument("--gate-net", type=cli.existing_file, required=True, help="a GateNet checkpoint (gate_net.pt)")
    ap.add_argument("--out", type=cli.out_file, required=True, help="the controller checkpoint to write")
    return ap


def main(args) -> None:
    from bulletrace.control.controller import with_gate_net

    print(f"wrote {with_gate_net(args.rung, args.gate_net, args.out)}")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
