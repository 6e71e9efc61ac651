"""The CPU's feature flags are read from /proc/cpuinfo's text, and bfloat16 training on a CPU
without it in hardware is said in one line."""

import pytest

from bulletrace.learning.cpu import cpu_flags, native_bfloat16, precision_notice

pytestmark = pytest.mark.unit

AVX2_HOST = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC
flags\t\t: fpu vme sse sse2 avx avx2 fma
bugs\t\t: sysret_ss_attrs

processor\t: 1
flags\t\t: fpu vme sse sse2 avx avx2 fma
"""
BF16_HOST = AVX2_HOST.replace("avx2 fma", "avx2 fma avx512f avx512_vnni avx512_bf16")


def test_flags_are_the_first_processors_words():
    assert cpu_flags(AVX2_HOST) == frozenset({"fpu", "vme", "sse", "sse2", "avx", "avx2", "fma"})
    assert cpu_flags("processor\t: 0\nmodel name\t: something\n") is None  # no flags line: not known


def test_bfloat16_in_hardware_is_the_avx512_bf16_or_amx_flag():
    assert native_bfloat16(cpu_flags(AVX2_HOST)) is False
    assert native_bfloat16(cpu_flags(BF16_HOST)) is True
    assert native_bfloat16(frozenset({"avx2", "amx_bf16"})) is True


def test_the_notice_is_said_for_bfloat16_on_a_cpu_without_it_only():
    line = precision_notice("bfloat16", cpu_flags(AVX2_HOST))
    assert line is not None and "\n" not in line and "avx512_bf16" in line and "float32" in line
    assert precision_notice("bfloat16", cpu_flags(BF16_HOST)) is None
    assert precision_notice("float32", cpu_flags(AVX2_HOST)) is None


class _Stop(Exception):
    pass


@pytest.mark.parametrize(("cpuinfo", "said"), [(AVX2_HOST, True), (BF16_HOST, False)])
def test_dagger_says_the_notice_before_it_starts(tmp_path, monkeypatch, capsys, cpuinfo, said):
    from bulletrace.learning import dagger
    from bulletrace.learning.dagger_config import preset_config

    (tmp_path / "cpuinfo").write_text(cpuinfo)
    monkeypatch.setattr("bulletrace.learning.cpu.CPUINFO", tmp_path / "cpuinfo")

    def stop(workers):
        raise _Stop  # the run's first step after the notice: nothing is flown or trained

    monkeypatch.setattr(dagger, "start_worker_server", stop)
    with pytest.raises(_Stop):
        dagger.train_dagger(preset_config("tiny", "image", train_precision="bfloat16"), tmp_path / "run")
    err = capsys.readouterr().err
    assert ("without bfloat16 in hardware" in err) is said and err.count("\n") == int(said)
