"""`bulletrace train-attention` from a checkout: the command is bulletrace/commands/train_attention.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("train-attention").build_parser, load("train-attention").main

if __name__ == "__main__":
    sys.exit(run("train-attention", sys.argv[1:], prog="train_attention.py"))
