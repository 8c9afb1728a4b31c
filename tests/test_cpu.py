"""The CPU's kind, faked for each kind there is: the flags, the libraries' caps, and what follows for
bfloat16 (``nemf_core.cpu``)."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import pytest

from nemf_core import cpu

AVX2 = {"sse4_2", "avx", "avx2", "fma", "f16c"}
AVX512 = AVX2 | {"avx512f", "avx512bw", "avx512vl", "avx512dq", "avx512cd"}
AVX512_BF16 = AVX512 | {"avx512_bf16", "avx512_vnni"}
AMX = AVX512_BF16 | {"amx_tile", "amx_bf16", "amx_int8"}
KINDS = {
    "baseline": {"sse4_2", "avx"},
    "avx2": AVX2,
    "avx512": AVX512,
    "avx512_bf16": AVX512_BF16,
    "amx": AMX,
}


@pytest.mark.parametrize("kind", list(KINDS))
def test_each_kind_is_told_by_its_flags_and_only_bfloat16_hardware_runs_bfloat16(kind):
    got = cpu.detect(KINDS[kind], {}, "Test CPU", "AVX2")
    assert got.isa == got.hardware_isa == kind and not got.capped
    assert got.bf16_hardware == (kind in ("avx512_bf16", "amx"))
    assert cpu.use_bf16(None, cpu=got) == got.bf16_hardware  # the default: bfloat16 where it pays
    assert cpu.precisions_available(got) == (("fp32", "bf16") if got.bf16_hardware else ("fp32",))
    assert kind in got.describe() and "Test CPU" in got.describe()


def test_the_libraries_caps_make_an_amx_machine_an_avx2_one():
    env = {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_ENABLE_INSTRUCTIONS": "AVX2"}
    got = cpu.detect(AMX, env, "Xeon", "AVX2")
    assert (got.isa, got.hardware_isa, got.capped, got.bf16_hardware) == ("avx2", "amx", True, False)
    assert got.caps == env and "capped from amx" in got.describe()
    for name, value in env.items():  # each cap alone is enough to rule bfloat16 hardware out
        assert not cpu.detect(AMX, {name: value}).bf16_hardware, name


@pytest.mark.parametrize(
    "value, isa",
    [
        ("AVX512_CORE", "avx512"),
        ("AVX512_CORE_VNNI", "avx512"),
        ("AVX512_CORE_BF16", "avx512_bf16"),
        ("AVX10_1_512", "avx512_bf16"),
        ("AVX512_CORE_AMX", "amx"),
        ("ALL", "amx"),
        ("AVX2_VNNI", "avx2"),
        ("SSE41", "baseline"),
    ],
)
def test_onednn_caps_by_name(value, isa):
    assert cpu.detect(AMX, {"ONEDNN_MAX_CPU_ISA": value}).isa == isa
    assert cpu.detect(AMX, {"DNNL_MAX_CPU_ISA": value}).isa == isa  # its older name


def test_a_cap_never_raises_the_kind():
    assert cpu.detect(AVX2, {"ONEDNN_MAX_CPU_ISA": "AVX512_CORE_AMX"}).isa == "avx2"
    assert cpu.detect(AVX512, {"ATEN_CPU_CAPABILITY": "avx512", "MKL_ENABLE_INSTRUCTIONS": "AVX512"}).isa == (
        "avx512"
    )
    assert cpu.detect(AMX, {"ATEN_CPU_CAPABILITY": "default"}).isa == "baseline"


def test_asking_for_bfloat16_without_the_hardware_warns_and_is_obeyed():
    avx2 = cpu.detect(AVX2, {}, "AMD EPYC")
    with pytest.warns(cpu.EmulatedBf16Warning, match="AMD EPYC.*no bfloat16 hardware"):
        assert cpu.use_bf16(True, "training", cpu=avx2) is True
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert cpu.use_bf16(True, cpu=cpu.detect(AMX, {})) is True  # no warning where it pays
        assert cpu.use_bf16(False, cpu=avx2) is False


def test_precisions_parse_and_default_to_what_the_cpu_has():
    avx2, amx = cpu.detect(AVX2, {}), cpu.detect(AMX, {})
    assert cpu.parse_precisions(None, avx2) == ("fp32",)
    assert cpu.parse_precisions("", amx) == ("fp32", "bf16")
    assert cpu.parse_precisions("bf16,fp32,bf16", amx) == ("bf16", "fp32")
    with pytest.warns(cpu.EmulatedBf16Warning):
        assert cpu.parse_precisions("fp32,bf16", avx2) == ("fp32", "bf16")
    with pytest.raises(ValueError, match="fp16"):
        cpu.parse_precisions("fp32,fp16", amx)


def test_this_machine_is_read_with_its_caps():
    """In a child with the AVX2 caps set, this machine (whatever it is) reports avx2 or less, without
    bfloat16 hardware; the JSON form carries the same fields."""
    code = (
        "from nemf_core.cpu import cpu_features as f; c = f(); "
        "print(c.isa, c.bf16_hardware, sorted(c.as_dict()))"
    )
    env = {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_ENABLE_INSTRUCTIONS": "AVX2"}
    out = subprocess.run(
        [sys.executable, "-c", code], env={**os.environ, **env}, capture_output=True, text=True, check=True
    ).stdout.split(maxsplit=2)
    assert out[0] in ("avx2", "baseline") and out[1] == "False"
    assert "bf16_hardware" in out[2] and "hardware_isa" in out[2]
    here = cpu.cpu_features()
    assert here.isa in cpu.ISAS and here.model
