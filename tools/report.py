"""`bulletrace report` from a checkout: the command is bulletrace/commands/report.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("report").build_parser, load("report").main

if __name__ == "__main__":
    sys.exit(run("report", sys.argv[1:], prog="report.py"))
