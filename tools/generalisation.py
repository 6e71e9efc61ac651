"""`bulletrace generalisation` from a checkout: the command is bulletrace/commands/generalisation.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("generalisation").build_parser, load("generalisation").main

if __name__ == "__main__":
    sys.exit(run("generalisation", sys.argv[1:], prog="generalisation.py"))
