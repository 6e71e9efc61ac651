"""`bulletrace probe-features` from a checkout: the command is bulletrace/commands/probe_features.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("probe-features").build_parser, load("probe-features").main

if __name__ == "__main__":
    sys.exit(run("probe-features", sys.argv[1:], prog="probe_features.py"))
