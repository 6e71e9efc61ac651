"""The command lines: one module per command, each with ``build_parser()`` and ``main(args)``.

``bulletrace <command> …`` (the console script, :func:`main`), ``python -m bulletrace <command> …``
and ``python tools/bench.py`` (the one shim in a checkout) run the same code. A command module
parses arguments only (with :mod:`bulletrace.commands.cli`); its work lives in the stage it belongs
to. The top floor: it may import every subpackage; nothing imports it.

Its modules import their stage's code inside ``main()``, not at the top: that code brings torch and
PyBullet (3 s), and ``--help`` and a user's mistake answer at once without them (0.6 s).
"""

from __future__ import annotations

import importlib
import os
import sys
from types import ModuleType

COMMANDS: dict[str, str] = {
    "fly": "fly a controller (or the expert) by the evaluation protocol",
    "demo": "race the shipped vision controller against the expert (video, plots)",
    "collect": "collect expert or replay episodes",
    "check-expert": "the expert over every lap, with perturbed starts",
    "make-laps": "generate a track's reference laps",
    "make-track": "draw a random track file (seeded), optionally with its laps",
    "random-tracks": "random tracks, and flights on them",
    "train-attention": "train the attention network",
    "eval-attention": "Table 1: the attention network on the test laps",
    "train-controller": "DAgger against the MPC expert",
    "gate-controller": "a ladder rung's network on GateNet and/or another input",
    "ladder": "the privileged ladder: what perception must deliver",
    "probe-features": "the position and gate probes (and GateNet)",
    "teacher-probe": "how predictable each teacher's labels are",
    "generalisation": "unseen random tracks and the on-board estimate",
    "estimator-check": "the EKF against ground truth",
    "report": "rebuild the study report from stored results",
    "reproduce": "the whole study, stage by stage (resumable)",
    "bench": "speed figures (JSON)",
    "bench-backends": "process vs Ray backends",
    "soak": "memory over many episodes",
}
"""Command name (as typed) -> what it does; the module is the name with ``_`` for ``-``."""


def load(name: str) -> ModuleType:
    """The module of command ``name`` (``fly``, ``make-laps``, …); ValueError for an unknown one."""
    if name not in COMMANDS:
        raise ValueError(f"unknown command {name!r}: expected one of {', '.join(COMMANDS)}")
    return importlib.import_module(f"bulletrace.commands.{name.replace('-', '_')}")


def run(name: str, argv: list[str], prog: str | None = None) -> int:
    """Run command ``name`` on ``argv``; returns its exit status (one-line errors, status 2)."""
    from bulletrace.commands import cli

    mod = load(name)
    ap = mod.build_parser()
    ap.prog = prog or f"bulletrace {name}"
    try:
        return cli.run(mod.main, ap, argv)
    except BrokenPipeError:  # a tool's output into `| head` (see main)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


def usage() -> str:
    """The console script's help: every command and what it does."""
    width = max(map(len, COMMANDS))
    lines = ["usage: bulletrace <command> [options]   (bulletrace <command> --help for its options)", "",
             "commands:"]
    lines += [f"  {n:<{width}}  {what}" for n, what in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """The ``bulletrace`` console script. Output into a pipe that closes early (``| head``) ends it
    quietly with status 141, as a process ended by SIGPIPE would.
    """
    try:
        return _main(argv)
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # Python flushes stdout at exit: into nothing, not the pipe
        return 141


def _main(argv: list[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0 if argv else 2
    if argv[0] in ("-V", "--version"):
        from importlib.metadata import PackageNotFoundError, version

        try:
            print(f"bulletrace {version('bulletrace')}")
        except PackageNotFoundError:
            print("bulletrace (not installed: a checkout)")
        return 0
    name = argv[0].replace("_", "-")
    if name not in COMMANDS:
        print(f"bulletrace: error: unknown command {argv[0]!r}  (bulletrace --help lists them)", file=sys.stderr)
        return 2
    return run(name, argv[1:])
