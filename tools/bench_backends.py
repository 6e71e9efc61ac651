"""`bulletrace bench-backends` from a checkout: the command is bulletrace/commands/bench_backends.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("bench-backends").build_parser, load("bench-backends").main

if __name__ == "__main__":
    sys.exit(run("bench-backends", sys.argv[1:], prog="bench_backends.py"))
