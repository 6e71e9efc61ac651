"""`bulletrace gate-controller` from a checkout: the command is bulletrace/commands/gate_controller.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("gate-controller").build_parser, load("gate-controller").main

if __name__ == "__main__":
    sys.exit(run("gate-controller", sys.argv[1:], prog="gate_controller.py"))
