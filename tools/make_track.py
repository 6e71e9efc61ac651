"""`bulletrace make-track` from a checkout: the command is bulletrace/commands/make_track.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("make-track").build_parser, load("make-track").main

if __name__ == "__main__":
    sys.exit(run("make-track", sys.argv[1:], prog="make_track.py"))
