"""`bulletrace random-tracks` from a checkout: the command is bulletrace/commands/random_tracks.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("random-tracks").build_parser, load("random-tracks").main

if __name__ == "__main__":
    sys.exit(run("random-tracks", sys.argv[1:], prog="random_tracks.py"))
