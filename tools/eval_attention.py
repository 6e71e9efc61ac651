"""`bulletrace eval-attention` from a checkout: the command is bulletrace/commands/eval_attention.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("eval-attention").build_parser, load("eval-attention").main

if __name__ == "__main__":
    sys.exit(run("eval-attention", sys.argv[1:], prog="eval_attention.py"))
