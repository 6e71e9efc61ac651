"""What every command-line tool shares: argument types checked at parse time, one clear
line for a user's mistake (exit 2; ``--debug`` shows the traceback), and output folders
that are not left behind empty when a run fails.

A tool builds its parser with :func:`parser` and runs its ``main(args)`` through
:func:`run`. Errors that are a user's to fix — a bad file or field (:class:`ConfigError`),
a bad value (``ValueError``), a missing file — print ``<tool>: error: <message>``.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import traceback
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from bulletrace.config import FLIGHT_CHECKS, MAX_IMAGE_SIDE, MIN_IMAGE_SIDE, STATE_SOURCES
from bulletrace.files import UnsafeFileError, cache_root, check_output_path, load_checkpoint_object, safe_name
from bulletrace.pool.allocator import keep_freed_memory
from bulletrace.pool.parallel import BACKENDS, Backend, Blob, default_workers, parse_ray_address

USER_ERRORS = (ValueError, FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError)


class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Help shows each option's default and keeps the description's line breaks; an option whose
    help says its default itself (or has none to say) is shown as written.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if "(default" in text or action.default is None or action.default is argparse.SUPPRESS:
            return text
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, not the whole usage block
        self.exit(2, f"{self.prog}: error: {message}  (see --help)\n")


def parser(doc: str | None, prog: str | None = None) -> argparse.ArgumentParser:
    """An ArgumentParser with the tool's docstring as description and ``--debug``."""
    ap = _Parser(prog=prog, description=doc, formatter_class=_Formatter)
    ap.add_argument("--debug", action="store_true", help="show the full traceback of an error")
    return ap


def run(main: Callable[[argparse.Namespace], Any], ap: argparse.ArgumentParser,
        argv: list[str] | None = None) -> int:
    """Parse ``argv``, call ``main(args)``; a user error prints one line and returns 2. The
    process's heap keeps freed memory for reuse first (:func:`bulletrace.pool.allocator.keep_freed_memory`).
    """
    args = ap.parse_args(argv)
    keep_freed_memory()
    try:
        with warnings.catch_warnings():  # a warning is one line naming the command, as an error is
            warnings.showwarning = lambda message, *_, **__: print(f"{ap.prog}: warning: {message}",
                                                                   file=sys.stderr)
            if getattr(args, "trust_unsigned", False):
                _sign_trusted(args)
            main(args)
    except KeyboardInterrupt:
        _close_bars()
        print(f"{ap.prog}: interrupted", file=sys.stderr)
        return 130
    except USER_ERRORS as e:
        _close_bars()
        if args.debug:
            traceback.print_exc()
        msg = str(e) if not isinstance(e, OSError) or not e.filename else f"{e.filename}: {e.strerror}"
        print(f"{ap.prog}: error: {msg}" + ("" if args.debug else "  (--debug for the traceback)"),
              file=sys.stderr)
        return 2
    return 0


def _close_bars() -> None:
    """Close the progress bars still open, so an error starts on a line of its own."""
    from tqdm import tqdm

    for bar in list(getattr(tqdm, "_instances", [])):
        bar.close()


def main_exit(main: Callable[[argparse.Namespace], Any], ap: argparse.ArgumentParser) -> None:
    """``sys.exit(run(main, ap))``: the last line of every tool."""
    sys.exit(run(main, ap))


# --- argument types (argparse turns their ArgumentTypeError into "argument --x: ...", exit 2)


def _number(text: str, kind: type) -> float | int:
    try:
        v = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, "
                                         f"got {text!r}") from None
    if isinstance(v, float) and not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def _checked(kind: type, ok: Callable[[Any], bool], expected: str, name: str) -> Callable[[str], Any]:
    def parse(text: str):
        v = _number(text, kind)
        if not ok(v):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text}")
        return v

    parse.__name__ = name  # argparse names the type in some messages
    return parse


positive_int = _checked(int, lambda v: v >= 1, "an integer >= 1", "positive_int")
nonneg_int = _checked(int, lambda v: v >= 0, "an integer >= 0", "nonneg_int")
nonneg_float = _checked(float, lambda v: v >= 0, "a finite number >= 0", "nonneg_float")
positive_float = _checked(float, lambda v: v > 0, "a finite number > 0", "positive_float")
fraction = _checked(float, lambda v: 0 < v <= 1, "a fraction in (0, 1]", "fraction")
image_side = _checked(int, lambda v: MIN_IMAGE_SIDE <= v <= MAX_IMAGE_SIDE,
                      f"an image side in [{MIN_IMAGE_SIDE}, {MAX_IMAGE_SIDE}] px", "image_side")


def bounded_int(low: int, high: int, name: str) -> Callable[[str], int]:
    """An integer argument in [low, high] (the limits of :mod:`bulletrace.config`)."""
    return _checked(int, lambda v: low <= v <= high, f"an integer in [{low}, {high}]", name)


# --- options shared by the tools, generated from the config dataclasses' fields -------------

def _setting(name: str, kind: type) -> Callable[[str], Any]:
    """The argument type of flight setting ``name``: parsed as ``kind`` and checked by the rule the
    configs use (:data:`bulletrace.config.FLIGHT_CHECKS`), so both refuse the same values.
    """
    ok, expected = FLIGHT_CHECKS[name]
    return _checked(kind, ok, expected, name)


seed = _setting("seed", int)


#: flag, argument type and help of each config field a tool exposes (defaults come from the config).
FIELD_OPTIONS: dict[str, tuple[str, Callable[[str], Any] | None, str]] = {
    "track": ("--track", None, "track name under worlds/ or a YAML path"),
    "laps_dir": ("--laps-dir", None, "the track's laps folder (none given: <track dir>/laps/<track file stem>)"),
    "repetitions": ("--reps", _setting("repetitions", int), "repetitions per lap"),
    "perturb_pos": ("--perturb-pos", _setting("perturb_pos", float), "m, uniform ± start position noise on each axis"),
    "perturb_vel": ("--perturb-vel", _setting("perturb_vel", float),
                    "m/s, uniform ± start velocity noise on each axis"),
    "width": ("--width", _setting("width", int), "camera image width, px"),
    "height": ("--height", _setting("height", int), "camera image height, px"),
    "camera_hz": ("--camera-hz", _setting("camera_hz", float), "camera rate, Hz"),
    "seed": ("--seed", _setting("seed", int), "seed (every flight derives its own from it)"),
    "state_source": ("--state-source", None, "what the policy and the expert fly on: the simulator's ground_truth; "
                                             "estimate, the EKF over the IMU and a motion-capture-like pose sensor; "
                                             "onboard, the drone's own IMU and camera (gate detections) and the "
                                             "known track, nothing else"),
}
CHOICES: dict[str, tuple[str, ...]] = {"state_source": STATE_SOURCES}


def add_config_options(ap: argparse.ArgumentParser, config: Any, fields: list[str],
                       help: dict[str, str] | None = None) -> None:
    """Add one option per field of the dataclass instance ``config`` (its value is the default;
    the flag, type and help are :data:`FIELD_OPTIONS`', ``help`` overrides the help). The parsed
    value lands under the field's own name: read them back with :func:`config_values`.
    """
    for name in fields:
        flag, kind, text = FIELD_OPTIONS[name]
        opts: dict[str, Any] = {"dest": name, "default": getattr(config, name), "help": (help or {}).get(name, text),
                                "metavar": flag[2:].upper().replace("-", "_")}
        if kind is not None:
            opts["type"] = kind
        if name in CHOICES:
            opts["choices"], opts["metavar"] = CHOICES[name], "{" + ",".join(CHOICES[name]) + "}"
        ap.add_argument(flag, **opts)


def config_values(args: argparse.Namespace, fields: list[str]) -> dict[str, Any]:
    """``{field: value}`` of the options :func:`add_config_options` added."""
    return {name: getattr(args, name) for name in fields}


def add_backend_options(ap: argparse.ArgumentParser, workers_help: str = "parallel workers") -> None:
    """``--workers``, ``--backend process|ray`` and ``--ray-address`` (see :mod:`bulletrace.pool.parallel`)."""
    ap.add_argument("--workers", type=positive_int, default=default_workers(),
                    help=f"{workers_help} (process backend: local processes; a local Ray: its CPUs)")
    ap.add_argument("--backend", choices=BACKENDS, default="process",
                    help="where flights run: local worker processes, or Ray tasks (pip install 'bulletrace[ray]')")
    ap.add_argument("--ray-address", type=ray_address, default=None,
                    help="with --backend ray: 'auto' or host:port of a running cluster (default: start a local "
                         "Ray for this run, every socket on 127.0.0.1; Ray has no authentication: see docs/ray.md)")


def ray_address(text: str) -> str:
    """``auto`` or ``host:port`` (see :func:`bulletrace.pool.parallel.parse_ray_address`)."""
    try:
        parse_ray_address(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix("--ray-address ")) from None
    return text


def backend(args: argparse.Namespace) -> Any:
    """The :class:`bulletrace.pool.parallel.Backend` of :func:`add_backend_options`' options."""
    return Backend(args.backend, args.workers, args.ray_address)


def existing_file(text: str) -> str:
    """A path to an existing regular file (a folder, FIFO or device is refused)."""
    if not text or not Path(text).is_file():
        raise argparse.ArgumentTypeError(f"no such file: {text!r}" if not Path(text).exists() or not text
                                         else f"{text}: not a regular file")
    return text


def shipped_or_file(text: str) -> str:
    """An existing file, ``expert``, or a shipped model's name (``vision_gatemap``, ``oracle``, …: its path)."""
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.study.model_cards import resolve_checkpoint  # here: torch (heavy), only for --ckpt

    try:
        return resolve_checkpoint(text)
    except FileNotFoundError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix(f"--ckpt {text}: ")) from None


def existing_dir(text: str) -> str:
    """A path to an existing folder."""
    if not text or not Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"no such folder: {text!r}" if not text or not Path(text).exists()
                                         else f"{text}: not a folder")
    return text


def out_dir(text: str) -> str:
    """An output folder that exists or can be made (not a file, not '', its parent writable),
    checked when the options are parsed, before any work.
    """
    try:
        check_output_path(text, "folder")
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def out_file(text: str) -> str:
    """An output file path whose folder exists or can be made (not a folder, not '')."""
    try:
        check_output_path(text, "file")
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def add_trust_unsigned(ap: argparse.ArgumentParser, *dests: str) -> None:
    """``--trust-unsigned``: the checkpoints in options ``dests`` may lack a checksum (an older
    format); each such file is used through a signed copy (:func:`signed_copy`). Without it an
    unsigned checkpoint is refused, since damage to it could not be detected.
    """
    ap.add_argument("--trust-unsigned", action="store_true",
                    help=f"use {'/'.join('--' + d.replace('_', '-') for d in dests)} even if it carries no checksum "
                         "(an older format): a signed copy under the cache is used; without it such a file is refused")
    ap.set_defaults(_trust_dests=dests)


def _sign_trusted(args: argparse.Namespace) -> None:
    for dest in getattr(args, "_trust_dests", ()):
        value = getattr(args, dest, None)
        paths = value if isinstance(value, list) else [value]
        signed = [signed_copy(v) if isinstance(v, str) and Path(v).is_file() else v for v in paths]
        setattr(args, dest, signed if isinstance(value, list) else signed[0])


def signed_copy(path: str) -> str:
    """``path`` if its checkpoint carries a checksum; else a copy with one, written once under the
    cache (``trusted/<sha256 of the file>.pt``) and said in one line. Raises ValueError for a file
    that is not a controller or attention checkpoint.
    """
    # here, not at the top: torch (heavy); every command imports cli when it parses its arguments
    from bulletrace.control.controller import CONTROLLER_KIND, save_controller
    from bulletrace.vision.attention.net import CHECKPOINT_KIND, save_checkpoint

    blob = Blob.from_path(path)  # read once, bounded: what is hashed is what is signed
    ckpt, _ = load_checkpoint_object(blob, "a controller or attention checkpoint .pt")
    kind = ckpt.get("kind") if isinstance(ckpt, dict) else None
    unsigned = (kind == CONTROLLER_KIND and ckpt.get("format_version") == 1) or \
               (kind == CHECKPOINT_KIND and ckpt.get("sha256") is None)
    if not unsigned:
        return path
    out = cache_root() / "trusted" / f"{blob.sha256}.pt"
    if not out.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        (save_controller if kind == CONTROLLER_KIND else save_checkpoint)(out, ckpt)
    print(f"--trust-unsigned: {path} carries no checksum; using its signed copy {out}", file=sys.stderr)
    return str(out)


def plain_name(what: str) -> Callable[[str], str]:
    """An argument type for a file or lap name that cannot leave its folder (see files.safe_name)."""
    def parse(text: str) -> str:
        try:
            return safe_name(text, what)
        except UnsafeFileError as e:
            raise argparse.ArgumentTypeError(str(e)) from None

    parse.__name__ = "plain_name"
    return parse


@contextmanager
def output_dir(path: str | Path) -> Iterator[Path]:
    """Yield ``path``; if the block fails and the folder was made for it, remove what is left
    unless it holds results (any file other than an index, a summary or a temporary file).
    """
    path = Path(path)
    top = None  # the highest folder of ``path`` that does not exist yet
    for p in [path, *path.parents]:
        if p.exists() or p.is_symlink():
            break
        top = p
    try:
        yield path
    except BaseException:
        if top is not None and path.is_dir():
            disposable = {"index.json", "summary.json", "config.json"}
            files = [p for p in path.rglob("*") if p.is_file()]
            if all(p.name in disposable or p.name.endswith(".tmp") for p in files):
                shutil.rmtree(path, ignore_errors=True)
                for p in path.parents:  # the empty folders made above it
                    if p == top.parent:
                        break
                    try:
                        p.rmdir()
                    except OSError:
                        break
        raise
