"""Fake CPU kinds for the bench tests: ``fake_cpu("amx")`` makes ``nemf_core.cpu.cpu_features()`` answer a
CPU of that kind (``cpu.detect`` on its flags, no caps) for the rest of the test."""

from __future__ import annotations

import pytest

from nemf_core import cpu

AVX2 = {"avx2", "fma"}
AVX512 = AVX2 | {"avx512f", "avx512bw", "avx512vl"}
KIND_FLAGS = {
    "avx2": AVX2,
    "avx512": AVX512,
    "avx512_bf16": AVX512 | {"avx512_bf16"},
    "amx": AVX512 | {"avx512_bf16", "amx_bf16", "amx_tile"},
}
KINDS = tuple(KIND_FLAGS)


@pytest.fixture()
def fake_cpu(monkeypatch):
    def fake(kind: str) -> cpu.CpuFeatures:
        features = cpu.detect(KIND_FLAGS[kind], {}, f"Fake {kind} CPU", "AVX512")
        assert features.isa == kind
        monkeypatch.setattr(cpu, "cpu_features", lambda: features)
        return features

    return fake
