"""Reading and writing files safely: one atomic writer, bounded reads of regular files only,
checksums, and names that cannot leave their folder.

Every file bulletrace reads from a user (tracks, laps, manifests, settings, checkpoints,
episode files) goes through :func:`read_bytes`: it refuses what is not a regular file (a
FIFO would block forever, a device never ends, a directory is a mistake) and anything
larger than the limit for its kind, with one line naming the file. Every result file is
written by :func:`write_bytes_atomic` / :func:`write_text_atomic`: a temporary name in the
same folder, then a rename, so a kill leaves the old file or the new one, never a mix.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
import socket
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

#: Largest text file read as configuration or settings (YAML, JSON, a manifest): 16 MiB.
#: The shipped tracks are ~1 KB and a 36-lap manifest ~40 KB; a larger file is a mistake.
MAX_TEXT_BYTES = 16 << 20
#: Largest lap CSV: 64 MiB (a 100 Hz lap of an hour is ~60 MB; the shipped laps are ~200 KB).
MAX_LAP_BYTES = 64 << 20
#: Largest checkpoint read into memory: 2 GiB (the shipped ones are 0.5-5 MB; a ResNet-18
#: controller at the paper's size is ~50 MB).
MAX_CHECKPOINT_BYTES = 2 << 30

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")


class UnsafeFileError(ValueError):
    """A path that is not a readable regular file of sane size, or a name that would leave its folder."""


def check_regular_file(path: str | Path, what: str, max_bytes: int) -> int:
    """Raise :class:`UnsafeFileError` (or FileNotFoundError) unless ``path`` is a regular file of
    at most ``max_bytes``; returns its size. ``what`` names the file's role in the message.
    """
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise FileNotFoundError(f"{p}: no such file (expected {what})") from None
    except OSError as e:  # a NUL in the name, a name too long, a loop of links, no permission
        raise UnsafeFileError(f"{p}: cannot be read ({e.strerror or type(e).__name__}; expected {what})") from None
    except ValueError as e:
        raise UnsafeFileError(f"{p}: not a usable path ({e}; expected {what})") from None
    if stat.S_ISDIR(st.st_mode):
        raise UnsafeFileError(f"{p}: is a directory (expected {what})")
    if not stat.S_ISREG(st.st_mode):
        kind = ("a FIFO" if stat.S_ISFIFO(st.st_mode) else "a device" if stat.S_ISCHR(st.st_mode) or
                stat.S_ISBLK(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
        raise UnsafeFileError(f"{p}: is {kind}, not a regular file (expected {what})")
    if st.st_size > max_bytes:
        raise UnsafeFileError(f"{p}: {st.st_size} bytes, more than the {max_bytes} allowed for {what}")
    return int(st.st_size)


def read_bytes(path: str | Path, what: str, max_bytes: int = MAX_TEXT_BYTES) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (see :func:`check_regular_file`)."""
    check_regular_file(path, what, max_bytes)
    try:
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as e:
        raise UnsafeFileError(f"{path}: cannot be read ({e.strerror or e}; expected {what})") from None
    if len(data) > max_bytes:  # grew since the check
        raise UnsafeFileError(f"{path}: more than the {max_bytes} bytes allowed for {what}")
    return data


def read_text(path: str | Path, what: str, max_bytes: int = MAX_TEXT_BYTES) -> str:
    """A regular UTF-8 text file (a byte-order mark is allowed) as a string."""
    data = read_bytes(path, what, max_bytes)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise UnsafeFileError(f"{path}: not UTF-8 text at byte {e.start} (expected {what})") from None


def read_json(path: str | Path, what: str, expect: type | tuple[type, ...] = dict) -> Any:
    """A JSON file whose top level is of type ``expect``; one line naming the file otherwise."""
    text = read_text(path, what)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e.msg} at line {e.lineno} column {e.colno}; expected {what})") \
            from None
    if not isinstance(data, expect):
        names = " or ".join(t.__name__ for t in (expect if isinstance(expect, tuple) else (expect,)))
        raise ValueError(f"{path}: top level is a {type(data).__name__}, expected a {names} ({what})")
    return data


def host_tag() -> str:
    """This machine's name as it appears in temporary file names (no dots or dashes)."""
    return socket.gethostname().replace(".", "_").replace("-", "_") or "host"


def tmp_path(path: Path) -> Path:
    """The temporary name a writer of ``path`` uses: ``.<name>.<host>-<pid>.tmp`` beside it."""
    return path.with_name(f".{path.name}.{host_tag()}-{os.getpid()}.tmp")


def write_bytes_atomic(path: str | Path, data: bytes, fsync: bool = False) -> Path:
    """Write ``data`` under a temporary name and rename it into place (optionally synced first)."""
    path = Path(path)
    tmp = tmp_path(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


@contextlib.contextmanager
def atomic_output(path: str | Path, suffix: str = "") -> Iterator[Path]:
    """The one rule for writing a file in place: yields a temporary path beside ``path`` (ending in
    ``suffix`` for libraries that pick the format from the name, e.g. ``.png``, ``.mp4``) for the
    caller's writer; renamed onto ``path`` when the block completes, removed if it raises.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_path(path).with_name(tmp_path(path).name + suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def cache_root() -> Path:
    """Where bulletrace keeps what it makes and can make again (textures, compiled MPC code, ONNX
    exports, the benchmark's scratch virtualenv): ``$BULLETRACE_CACHE``, else ``~/.cache/bulletrace``.
    """
    root = os.environ.get("BULLETRACE_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "bulletrace"


def write_text_atomic(path: str | Path, text: str, fsync: bool = False) -> Path:
    """Write a text file atomically: a kill leaves the old file or the new, never a mix."""
    return write_bytes_atomic(path, text.encode(), fsync)


def refresh_text(path: str | Path, text: str) -> bool:
    """Make a derived file (a summary made from other results) hold ``text``: written atomically
    unless it already holds exactly that; a damaged or edited one is replaced. True if written.
    """
    path = Path(path)
    try:
        if path.is_file() and path.read_bytes() == text.encode():
            return False
    except OSError:
        pass
    write_text_atomic(path, text)
    return True


def holds_json(path: str | Path, expect: type = dict) -> bool:
    """True if ``path`` is a readable JSON file whose top level is an ``expect``."""
    try:
        read_json(path, "a result file", expect)
    except (OSError, ValueError):
        return False
    return True


def safe_name(name: str, what: str) -> str:
    """``name`` if it is a plain file or folder name (letters, digits, ``_ . + -``; not starting
    with a dot, no separator, no ``..``); else :class:`UnsafeFileError`: it would leave its folder.
    """
    if not isinstance(name, str) or not _NAME.fullmatch(name) or ".." in name or len(name) > 128:
        raise UnsafeFileError(f"{what} {name!r}: expected a plain name (letters, digits, '_', '.', '+', '-'; "
                              "no '/' or '..', at most 128 characters)")
    return name


#: File systems that are the kernel's, not storage: an output there is refused before any work.
PSEUDO_FILE_SYSTEMS = frozenset({
    "proc", "sysfs", "devtmpfs", "devpts", "cgroup", "cgroup2", "debugfs", "tracefs", "securityfs", "pstore",
    "bpf", "configfs", "fusectl", "mqueue", "hugetlbfs", "autofs", "binfmt_misc", "efivarfs", "rpc_pipefs", "nsfs"})


def _mount_type(path: Path) -> str | None:
    """The file-system type of the mount holding the existing, resolved ``path`` (None if unknown)."""
    try:
        lines = Path("/proc/self/mounts").read_text().splitlines()
    except OSError:
        return None
    best, kind = "", None
    for line in lines:
        parts = line.split()
        if len(parts) < 3:
            continue
        mount = parts[1].replace("\\040", " ")
        if (str(path) == mount or str(path).startswith(mount.rstrip("/") + "/")) and len(mount) >= len(best):
            best, kind = mount, parts[2]
    return kind


def path_problem(p: Path) -> str | None:
    """Why ``p`` cannot be a path at all (a name over the file system's limit, a loop of links), or None."""
    try:
        name_max = os.pathconf("/", "PC_NAME_MAX")
        path_max = os.pathconf("/", "PC_PATH_MAX")
    except (OSError, ValueError):
        name_max, path_max = 255, 4096
    for part in p.parts:
        if len(os.fsencode(part)) > name_max:
            return f"the name {part[:24]!r}... is {len(os.fsencode(part))} bytes, more than the {name_max} " \
                   "the file system allows"
    if len(os.fsencode(str(p.absolute()))) >= path_max:
        return f"the path is longer than the {path_max} bytes the system allows"
    try:
        p.resolve()
    except RuntimeError:  # Python < 3.13 raises this for a loop
        return "it runs through a loop of symbolic links"
    except OSError as e:
        return f"it cannot be followed ({e.strerror or type(e).__name__})"
    for q in [p, *p.parents]:  # every link on the way must lead somewhere or nowhere, never round
        try:
            os.stat(q)
        except FileNotFoundError:
            continue
        except OSError as e:
            if e.errno == errno.ELOOP:
                return "it runs through a loop of symbolic links"
            if e.errno != errno.ENOTDIR:
                return f"{q} cannot be read ({e.strerror})"
    return None


def check_output_path(text: str, kind: str = "folder") -> Path:
    """``text`` as an output path that can be made, checked before any work is done.

    ``kind`` ``folder``: an existing directory or a path that can be created (not an existing
    file); ``file``: not an existing directory, its folder existing or creatable. Empty strings,
    NUL bytes, names longer than the file system allows, loops of symbolic links, the kernel's
    pseudo file systems (``/proc``, ``/sys``, …) and unwritable parents are refused. Raises
    ValueError with one line.
    """
    if not text or not text.strip():
        raise ValueError(f"expected a {kind} path, got an empty string")
    if "\0" in text:
        raise ValueError(f"{text!r}: a path may not contain a NUL byte")
    p = Path(text)
    shown = text if len(text) <= 80 else text[:60] + "..." + text[-16:]
    problem = path_problem(p)
    if problem:
        raise ValueError(f"{shown}: cannot be an output {kind}: {problem}")
    if p.exists() or p.is_symlink():
        if kind == "folder" and not p.is_dir():
            raise ValueError(f"{p}: exists and is not a folder (expected an output folder)")
        if kind == "file" and p.is_dir():
            raise ValueError(f"{p}: is a folder (expected an output file)")
        if kind == "file" and not p.is_file():
            raise ValueError(f"{p}: exists and is not a regular file (expected an output file)")
    parent = p if (kind == "folder" and p.is_dir()) else p.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"{p}: {parent} is not a folder (expected an output {kind})")
    fs = _mount_type(parent.resolve())
    if fs in PSEUDO_FILE_SYSTEMS:
        raise ValueError(f"{p}: {parent} is on the kernel's {fs} file system, not storage (expected an output {kind})")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{p}: {parent} is not writable (expected an output {kind})")
    return p


class ChecksumMismatch(ValueError):
    """Stored and recomputed checksums differ (a damaged file)."""


def _feed(h: Any, obj: Any) -> None:
    if isinstance(obj, (np.ndarray, np.generic)):  # first: np.float64 is also a float
        _feed_array(h, np.asarray(obj))
    elif isinstance(obj, bytes):
        h.update(f"bytes:{len(obj)}:".encode() + obj)
    elif obj is None or isinstance(obj, (bool, int, str)):
        h.update(f"{type(obj).__name__}:{obj!r};".encode())
    elif isinstance(obj, float):
        h.update(f"float:{obj!r};".encode())
    elif isinstance(obj, dict):
        h.update(f"dict:{len(obj)}{{".encode())
        for key in sorted(obj, key=str):
            _feed(h, str(key))
            _feed(h, obj[key])
        h.update(b"}")
    elif isinstance(obj, (list, tuple)):
        h.update(f"list:{len(obj)}[".encode())
        for v in obj:
            _feed(h, v)
        h.update(b"]")
    elif type(obj).__module__.startswith("torch"):  # a tensor (torch imported only by its users)
        t = obj.detach().cpu().contiguous()
        if t.dtype.is_floating_point and t.dtype.itemsize == 2:  # bfloat16 / half: no numpy twin for bf16
            t = t.float()
        _feed_array(h, t.numpy())
    else:
        raise TypeError(f"cannot checksum a {type(obj).__name__}")


def _feed_array(h: Any, a: np.ndarray) -> None:
    a = np.ascontiguousarray(a)
    if a.dtype.byteorder == ">":
        a = a.astype(a.dtype.newbyteorder("<"))
    h.update(f"array:{a.dtype.str}:{a.shape}[".encode())
    if a.dtype.kind in "OUS":
        h.update(repr(a.tolist()).encode())
    else:
        h.update(a.tobytes())
    h.update(b"]")


def content_sha256(obj: Any) -> str:
    """SHA-256 hex digest of a nested structure of plain values, dicts, lists, tensors and arrays."""
    h = hashlib.sha256()
    _feed(h, obj)
    return h.hexdigest()


def non_finite(tensors: dict[str, Any]) -> list[str]:
    """Names of the floating-point tensors or arrays in ``tensors`` holding NaN or ±inf."""
    bad = []
    for name, t in tensors.items():
        if type(t).__module__.startswith("torch"):
            if t.dtype.is_floating_point and not bool(t.isfinite().all()):
                bad.append(name)
        else:
            a = np.asarray(t)
            if a.dtype.kind in "fc" and not np.isfinite(a).all():
                bad.append(name)
    return bad


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: missing, not a regular file, not a torch file, of another
    kind, damaged (its content against its sha256), without a checksum, or with non-finite weights.
    The message is one line naming the file (``<checkpoint>`` for a dict): ``<where>: <problem>``.
    """

    def __init__(self, where: str, problem: str | None = None):
        self.source, self.problem = (where, problem) if problem is not None else ("", where)
        super().__init__(where if problem is None else f"{where}: {problem}")

    def __str__(self) -> str:  # KeyError (a base of a subclass) would quote the message
        return str(self.args[0])


def load_checkpoint_object(source: Any, what: str) -> tuple[Any, str]:
    """The one way bulletrace reads a torch file: (the object, the name errors give it).

    ``source``: a path (a regular file of at most :data:`MAX_CHECKPOINT_BYTES`), an object with the
    file's ``data`` bytes and its ``name`` (a worker's Blob), or an already loaded dict. The bytes are
    read once and unpickled with ``torch.load(weights_only=True)``: tensors and plain values only,
    never code. :class:`CheckpointError` names the file and ``what`` was expected. Check the result
    with :func:`verify_checkpoint`.
    """
    import io
    import pickle
    import zipfile

    import torch  # heavy: imported by the readers of checkpoints only

    if isinstance(source, dict):
        return source, "<checkpoint>"
    if hasattr(source, "data") and hasattr(source, "name"):
        data, where = bytes(source.data), str(source.name)
    else:
        where = str(source)
        if not Path(source).exists():
            raise _not_found(where, what)
        if Path(source).is_dir():
            raise CheckpointError(where, f"expected {what}; it is a directory")
        try:
            data = read_bytes(source, what, MAX_CHECKPOINT_BYTES)
        except UnsafeFileError as e:
            problem = str(e).split(": ", 1)[-1].replace(f" (expected {what})", "")
            raise CheckpointError(where, f"expected {what}; {problem}") from None
    if not data:
        raise CheckpointError(where, f"expected {what}; the file is empty")
    try:
        return torch.load(io.BytesIO(data), map_location="cpu", weights_only=True), where
    except MemoryError:
        raise
    except Exception as e:  # torch / pickle / zip errors of every kind for a damaged or foreign file
        if not zipfile.is_zipfile(io.BytesIO(data)):
            problem = (f"it is not a torch file: torch.load cannot read these {len(data)} bytes "
                       f"({type(e).__name__}); text, other binary data or a truncated checkpoint?")
        elif isinstance(e, pickle.UnpicklingError) and "weights only" in str(e).lower():
            problem = ("it is a torch file holding Python objects other than tensors and plain types "
                       "(dict, list, str, numbers), which are not loaded")
        else:
            first = str(e).splitlines()[0][:200] if str(e) else ""
            problem = f"it is a damaged torch file ({type(e).__name__}: {first})"
        raise CheckpointError(where, f"expected {what}; {problem}") from None


class CheckpointNotFoundError(CheckpointError, FileNotFoundError):
    """No file at the checkpoint path (also a :class:`FileNotFoundError`)."""


def _not_found(where: str, what: str) -> CheckpointNotFoundError:
    return CheckpointNotFoundError(where, f"expected {what}; no such file")


def verify_checkpoint(ckpt: dict[str, Any], where: str, digest: Any, what: str, weights: Any = None) -> None:
    """The checks every checkpoint passes after :func:`load_checkpoint_object`: its stored
    ``sha256`` equals ``digest(ckpt)`` (a missing one is refused: damage could not be detected; the
    commands' ``--trust-unsigned`` signs a copy) and every tensor of ``weights`` (default its
    ``state_dict``) is finite. ``digest`` None: the file format carries no checksum (a foreign
    state dict, e.g. pretrained ImageNet weights): only the finite check.
    """
    if digest is not None:
        stored = ckpt.get("sha256")
        if not isinstance(stored, str):
            raise CheckpointError(where, f"{what} that carries no checksum, so damage cannot be detected: refused. "
                                         "If you trust the file, pass --trust-unsigned (a signed copy is used)")
        try:
            actual = digest(ckpt)
        except TypeError as e:
            raise CheckpointError(where, f"not {what} (a field that is not a checkpoint value: {e})") from None
        if actual != stored:
            raise CheckpointError(where, "damaged file: the checkpoint's content does not match its sha256 "
                                         f"(stored {stored[:12]}, computed {actual[:12]})")
    bad = non_finite(ckpt.get("state_dict", {}) if weights is None else weights)
    if bad:
        raise CheckpointError(where, f"non-finite weights (NaN or inf) in {', '.join(bad[:5])}"
                                     f"{' ...' if len(bad) > 5 else ''}")
