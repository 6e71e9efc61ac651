"""`bulletrace bench` from a checkout: the command is bulletrace/commands/bench.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("bench").build_parser, load("bench").main

if __name__ == "__main__":
    sys.exit(run("bench", sys.argv[1:], prog="bench.py"))
