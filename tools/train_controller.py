"""`bulletrace train-controller` from a checkout: the command is bulletrace/commands/train_controller.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("train-controller").build_parser, load("train-controller").main

if __name__ == "__main__":
    sys.exit(run("train-controller", sys.argv[1:], prog="train_controller.py"))
