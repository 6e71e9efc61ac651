"""`bulletrace soak` from a checkout: the command is bulletrace/commands/soak.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("soak").build_parser, load("soak").main

if __name__ == "__main__":
    sys.exit(run("soak", sys.argv[1:], prog="soak.py"))
