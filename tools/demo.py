"""`bulletrace demo` from a checkout: the command is bulletrace/commands/demo.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("demo").build_parser, load("demo").main

if __name__ == "__main__":
    sys.exit(run("demo", sys.argv[1:], prog="demo.py"))
