"""`bulletrace make-laps` from a checkout: the command is bulletrace/commands/make_laps.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("make-laps").build_parser, load("make-laps").main

if __name__ == "__main__":
    sys.exit(run("make-laps", sys.argv[1:], prog="make_laps.py"))
