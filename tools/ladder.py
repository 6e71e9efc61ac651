"""`bulletrace ladder` from a checkout: the command is bulletrace/commands/ladder.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("ladder").build_parser, load("ladder").main

if __name__ == "__main__":
    sys.exit(run("ladder", sys.argv[1:], prog="ladder.py"))
