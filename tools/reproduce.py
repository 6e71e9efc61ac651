"""`bulletrace reproduce` from a checkout: the command is bulletrace/commands/reproduce.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("reproduce").build_parser, load("reproduce").main

if __name__ == "__main__":
    sys.exit(run("reproduce", sys.argv[1:], prog="reproduce.py"))
