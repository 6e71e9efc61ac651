"""`bulletrace fly` from a checkout: the command is bulletrace/commands/fly.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("fly").build_parser, load("fly").main

if __name__ == "__main__":
    sys.exit(run("fly", sys.argv[1:], prog="fly.py"))
