"""`bulletrace check-expert` from a checkout: the command is bulletrace/commands/check_expert.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("check-expert").build_parser, load("check-expert").main

if __name__ == "__main__":
    sys.exit(run("check-expert", sys.argv[1:], prog="check_expert.py"))
