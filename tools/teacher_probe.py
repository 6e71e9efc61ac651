"""`bulletrace teacher-probe` from a checkout: the command is bulletrace/commands/teacher_probe.py (--help)."""

import sys

from bulletrace.commands import load, run

build_parser, main = load("teacher-probe").build_parser, load("teacher-probe").main

if __name__ == "__main__":
    sys.exit(run("teacher-probe", sys.argv[1:], prog="teacher_probe.py"))
