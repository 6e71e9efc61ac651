"""`bulletrace estimator-check` from a checkout: the command is bulletrace/commands/estimator_check.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("estimator-check").build_parser, load("estimator-check").main

if __name__ == "__main__":
    sys.exit(run("estimator-check", sys.argv[1:], prog="estimator_check.py"))
