"""`bulletrace collect` from a checkout: the command is bulletrace/commands/collect.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("collect").build_parser, load("collect").main

if __name__ == "__main__":
    sys.exit(run("collect", sys.argv[1:], prog="collect.py"))
