"""What this CPU computes natively, as Linux reports it (``/proc/cpuinfo``'s flags).

Used to say in one line when an option asks for arithmetic the CPU only emulates: bfloat16
training (``DaggerConfig.train_precision``) ran ~9x slower than float32 on an AVX2-only host
and ~1.5x faster on one with AVX-512 BF16 (docs/bench.md).
"""

from __future__ import annotations

from pathlib import Path

CPUINFO = Path("/proc/cpuinfo")
# Either gives bfloat16 dot products in hardware (AVX-512 BF16; AMX tiles).
BFLOAT16_FLAGS = frozenset({"avx512_bf16", "amx_bf16"})


def cpu_flags(cpuinfo: str | None = None) -> frozenset[str] | None:
    """The first processor's feature flags from ``cpuinfo`` (default: read ``/proc/cpuinfo``);
    None where there is no such file or it names no flags (not Linux on x86, say).
    """
    if cpuinfo is None:
        try:
            cpuinfo = CPUINFO.read_text()
        except OSError:
            return None
    for line in cpuinfo.splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip() == "flags":
            return frozenset(value.split())
    return None


def native_bfloat16(flags: frozenset[str] | None = None) -> bool | None:
    """True / False: whether the CPU has bfloat16 arithmetic in hardware; None: not known here."""
    flags = cpu_flags() if flags is None else flags
    return None if flags is None else bool(flags & BFLOAT16_FLAGS)


def precision_notice(precision: str, flags: frozenset[str] | None = None) -> str | None:
    """One line to say before training in ``precision`` on a CPU without it in hardware, else None."""
    if precision != "bfloat16" or native_bfloat16(flags) is not False:
        return None
    return ("bulletrace: train_precision bfloat16 on a CPU without bfloat16 in hardware (no avx512_bf16 or "
            "amx_bf16 flag): its steps run emulated (measured ~9x slower than float32 on an AVX2 host; "
            "docs/bench.md)")
