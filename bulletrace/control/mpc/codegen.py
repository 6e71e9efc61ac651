"""C code generation of the MPC's model functions, the compiled-library cache, buffered CasADi calls.

See :mod:`bulletrace.control.mpc` for the cache location and the interpreted fallback.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path
from typing import Any, cast

import casadi as ca
import numpy as np

from bulletrace.control.mpc.config import MPCConfig
from bulletrace.files import cache_root


def _cache_root(config: MPCConfig) -> Path:
    if config.cache_dir:
        return Path(config.cache_dir)

    return cache_root() / "mpc"


def _find_compiler() -> str | None:
    for name in (os.environ.get("CC"), "gcc", "cc", "clang"):
        path = shutil.which(name) if name else None
        if path:
            return path
    return None


def _compile(fns: dict[str, ca.Function], config: MPCConfig) -> dict[str, ca.Function] | None:
    """Compiled copies of ``fns`` (cached by source hash), or None if that fails."""
    cc = _find_compiler()
    if cc is None:
        warnings.warn("no C compiler found: the MPC runs its model functions interpreted "
                      "(slower)", RuntimeWarning, stacklevel=3)
        return None
    gen = ca.CodeGenerator("bulletrace_mpc.c", {"with_header": False})
    for f in fns.values():
        gen.add(f)
    with tempfile.TemporaryDirectory() as tmp:
        gen.generate(tmp + os.sep)
        source = Path(tmp, "bulletrace_mpc.c").read_text()
    flags = list(config.cc_flags)
    key = hashlib.sha256((source + "\0" + " ".join(flags)).encode()).hexdigest()[:20]
    out_dir = _cache_root(config) / key
    lib = out_dir / "bulletrace_mpc.so"
    try:
        if not lib.exists():
            out_dir.mkdir(parents=True, exist_ok=True)
            # Unique temporary names, then an atomic rename: parallel workers may build
            # the same library at the same time.
            fd, tmp_c = tempfile.mkstemp(suffix=".c", dir=out_dir)
            with os.fdopen(fd, "w") as fh:
                fh.write(source)
            tmp_so = tmp_c[:-2] + ".so"
            try:
                subprocess.run([cc, *flags, "-fPIC", "-shared", tmp_c, "-o", tmp_so, "-lm"],
                               check=True, capture_output=True, timeout=300)
                os.chmod(tmp_so, 0o755)
                os.replace(tmp_so, lib)
                os.chmod(tmp_c, 0o644)
                os.replace(tmp_c, out_dir / "bulletrace_mpc.c")
            finally:
                for p in (tmp_c, tmp_so):
                    if os.path.exists(p):
                        os.remove(p)
        return {name: ca.external(name, str(lib)) for name in fns}
    except (OSError, subprocess.SubprocessError, RuntimeError) as e:
        detail = getattr(e, "stderr", b"") or b""
        warnings.warn(f"MPC code generation failed, running interpreted: {e} "
                      f"{detail.decode(errors='replace')[:500]}", RuntimeWarning, stacklevel=3)
        return None


class _Buffered:
    """A CasADi function evaluated on preallocated numpy arrays (no conversions).

    ``fresh`` rebuilds the FunctionBuffer for every call: CasADi 3.8's HPIPM interface
    returns the first solution again on a reused buffer.
    """

    def __init__(self, f: ca.Function, args: dict[str, np.ndarray], res: dict[str, np.ndarray],
                 fresh: bool = False):
        self.f, self.fresh = f, fresh
        self.args = [(f.index_in(name), a) for name, a in args.items()]
        self.res = [(f.index_out(name), a) for name, a in res.items()]
        for i, a in self.args:
            assert a.size == f.nnz_in(i) and a.flags.c_contiguous, f.name_in(i)
        for i, a in self.res:
            assert a.size == f.nnz_out(i) and a.flags.c_contiguous, f.name_out(i)
        self._bind()

    def _bind(self) -> None:
        self.fb, self.evaluate = self.f.buffer()
        fb = cast(Any, self.fb)  # CasADi's stub wants a size for set_arg/set_res (the buffer carries it)
        for i, a in self.args:
            fb.set_arg(i, a.data)  # the array's own buffer (a memoryview)
        for i, a in self.res:
            fb.set_res(i, a.data)

    def __call__(self) -> int:
        if self.fresh:
            self._bind()
        self.evaluate()
        return self.fb.ret()
