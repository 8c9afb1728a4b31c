"""What this CPU offers for matrix products, and where bfloat16 pays.

The machines this project runs on differ: an Intel CPU with AMX multiplies bfloat16 matrices several
times faster than float32; one with AVX-512 but no bfloat16 instructions runs bfloat16 products slower
than float32 (oneDNN converts them); one with AVX2 only emulates them (about 24-40x slower than
float32). :func:`cpu_features` says which kind this is, and :func:`use_bf16` turns a bfloat16 request
into a choice: bfloat16 where the CPU has bfloat16 hardware (AMX or AVX-512 BF16), float32 elsewhere,
unless the caller asks for it explicitly (then with a warning that it is emulated).

The libraries' own caps are honoured, so that a capped run on a larger CPU is what it imitates:
``ATEN_CPU_CAPABILITY`` (torch's elementwise kernels), ``ONEDNN_MAX_CPU_ISA`` (or ``DNNL_MAX_CPU_ISA``:
oneDNN, which runs the bfloat16 products) and ``MKL_ENABLE_INSTRUCTIONS`` (MKL, the float32 ones). With
``ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2 MKL_ENABLE_INSTRUCTIONS=AVX2`` an AMX machine reports
``avx2``.
"""

from __future__ import annotations

import os
import platform
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

ISAS = ("baseline", "avx2", "avx512", "avx512_bf16", "amx")
"""The kinds, weakest first: no AVX2; AVX2 (and FMA); AVX-512; AVX-512 with BF16 dot products; AMX tiles
(bfloat16 matrix units)."""

BF16_ISAS = ("avx512_bf16", "amx")
"""The kinds with bfloat16 hardware: bfloat16 products pay there only."""

CAP_VARIABLES = ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA", "DNNL_MAX_CPU_ISA", "MKL_ENABLE_INSTRUCTIONS")

_TOP = len(ISAS) - 1


@dataclass(frozen=True)
class CpuFeatures:
    """The CPU's matrix-product kind as the libraries will use it.

    ``isa``: the effective kind (one of ``ISAS``), the hardware's capped by the variables in ``caps``;
    ``hardware_isa``: what the processor itself has; ``model``: its name; ``torch_capability``: what
    torch's dispatcher chose (``torch.backends.cpu.get_cpu_capability()``)."""

    model: str
    isa: str
    hardware_isa: str
    torch_capability: str
    caps: dict[str, str] = field(default_factory=dict)

    @property
    def bf16_hardware(self) -> bool:
        """Whether bfloat16 products run on bfloat16 units here (not converted or emulated)."""
        return self.isa in BF16_ISAS

    @property
    def capped(self) -> bool:
        return self.isa != self.hardware_isa

    def describe(self) -> str:
        """One line, e.g. ``AMD EPYC: avx2 (bfloat16 emulated: float32 products)``."""
        kind = self.isa + (f", capped from {self.hardware_isa}" if self.capped else "")
        bf16 = "bfloat16 hardware" if self.bf16_hardware else "no bfloat16 hardware: float32 products"
        return f"{self.model}: {kind} ({bf16}; torch kernels {self.torch_capability})"

    def as_dict(self) -> dict:
        return {
            "model": self.model,
            "isa": self.isa,
            "hardware_isa": self.hardware_isa,
            "bf16_hardware": self.bf16_hardware,
            "torch_capability": self.torch_capability,
            "caps": dict(self.caps),
        }


def hardware_isa(flags: set[str]) -> str:
    """The strongest kind that the processor flags (as /proc/cpuinfo names them) support."""
    if not {"avx2", "fma"} <= flags:
        return "baseline"
    if not {"avx512f", "avx512bw", "avx512vl"} <= flags:
        return "avx2"
    if {"amx_bf16", "amx_tile"} <= flags:
        return "amx"
    if "avx512_bf16" in flags:
        return "avx512_bf16"
    return "avx512"


def _aten_cap(value: str) -> int:
    v = value.strip().lower()
    if v == "default":
        return ISAS.index("baseline")
    if v == "avx2":
        return ISAS.index("avx2")
    return _TOP  # avx512 (or an unknown value): torch's kernels do not reach the bfloat16 products


def _onednn_cap(value: str) -> int:
    v = value.strip().upper()
    if v in ("", "ALL", "DEFAULT"):
        return _TOP
    if "AMX" in v:
        return ISAS.index("amx")
    if v.startswith("AVX10") or v in ("AVX512_CORE_BF16", "AVX512_CORE_FP16"):
        return ISAS.index("avx512_bf16")
    if v.startswith("AVX512"):
        return ISAS.index("avx512")
    if v.startswith("AVX2"):
        return ISAS.index("avx2")
    return ISAS.index("baseline")  # SSE41, AVX


def _mkl_cap(value: str) -> int:
    v = value.strip().upper()
    if v.startswith("AVX512") or v == "":
        return _TOP  # MKL runs the float32 products only
    if v.startswith("AVX2"):
        return ISAS.index("avx2")
    return ISAS.index("baseline")  # SSE4_2, AVX


_CAPS = {
    "ATEN_CPU_CAPABILITY": _aten_cap,
    "ONEDNN_MAX_CPU_ISA": _onednn_cap,
    "DNNL_MAX_CPU_ISA": _onednn_cap,
    "MKL_ENABLE_INSTRUCTIONS": _mkl_cap,
}


def detect(
    flags: set[str], env: Mapping[str, str], model: str = "", torch_capability: str = ""
) -> CpuFeatures:
    """The ``CpuFeatures`` of a processor with ``flags`` under the environment ``env`` (only the
    variables of ``CAP_VARIABLES`` are read). Pure: tests fake every kind through it."""
    hw = hardware_isa(flags)
    level = ISAS.index(hw)
    caps = {name: env[name] for name in CAP_VARIABLES if env.get(name)}
    for name, value in caps.items():
        level = min(level, _CAPS[name](value))
    return CpuFeatures(model or "unknown CPU", ISAS[level], hw, torch_capability or "unknown", caps)


def _proc_cpuinfo() -> tuple[set[str], str]:
    """(flags, model name) of the first processor in /proc/cpuinfo (empty where there is none)."""
    path = Path("/proc/cpuinfo")
    flags: set[str] = set()
    model = ""
    try:
        text = path.read_text()
    except OSError:
        return flags, model
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "flags" and not flags:
            flags = set(value.split())
        elif key == "model name" and not model:
            model = value.strip()
        if flags and model:
            break
    return flags, model


def _torch_flags() -> set[str]:
    """The same flags from torch's cpuinfo (for systems without /proc/cpuinfo)."""
    import torch

    probes = {
        "avx2": "_is_avx2_supported",
        "avx512f": "_is_avx512_supported",
        "avx512_bf16": "_is_avx512_bf16_supported",
        "amx_tile": "_is_amx_tile_supported",
    }
    flags: set[str] = set()
    for flag, name in probes.items():
        probe = getattr(torch.cpu, name, None)
        if probe is not None and probe():
            flags.add(flag)
    if "avx2" in flags:
        flags.add("fma")
    if "avx512f" in flags:
        flags |= {"avx512bw", "avx512vl"}
    if "amx_tile" in flags and "avx512_bf16" in flags:
        flags.add("amx_bf16")
    return flags


@lru_cache(maxsize=1)
def cpu_features() -> CpuFeatures:
    """This process's CPU (read once): /proc/cpuinfo's flags, else torch's, capped by the environment."""
    import torch

    flags, model = _proc_cpuinfo()
    if not flags:
        flags = _torch_flags()
    return detect(flags, os.environ, model or platform.processor(), torch.backends.cpu.get_cpu_capability())


class EmulatedBf16Warning(UserWarning):
    """bfloat16 was asked for on a CPU without bfloat16 hardware."""


def use_bf16(requested: bool | None, what: str = "bfloat16", cpu: CpuFeatures | None = None) -> bool:
    """Whether to run bfloat16 products: ``requested`` None (the default everywhere) means where the
    CPU has bfloat16 hardware; True runs them anyway, warning (``EmulatedBf16Warning``) where they are
    converted or emulated; False never."""
    cpu = cpu or cpu_features()
    if requested is None:
        return cpu.bf16_hardware
    if requested and not cpu.bf16_hardware:
        warnings.warn(
            f"{what}: bfloat16 asked for on {cpu.model} ({cpu.isa}), which has no bfloat16 hardware: "
            "its products are converted or emulated and run slower than float32",
            EmulatedBf16Warning,
            stacklevel=2,
        )
    return bool(requested)


def precisions_available(cpu: CpuFeatures | None = None) -> tuple[str, ...]:
    """The precisions a bench measures by default: fp32, and bf16 where the CPU has bfloat16 hardware."""
    cpu = cpu or cpu_features()
    return ("fp32", "bf16") if cpu.bf16_hardware else ("fp32",)


def parse_precisions(text: str | None, cpu: CpuFeatures | None = None) -> tuple[str, ...]:
    """A bench's ``--precisions`` (comma-separated fp32 and/or bf16; None or empty: the CPU's
    ``precisions_available``). Raises ValueError naming a bad entry; bf16 asked for explicitly on a CPU
    without bfloat16 hardware warns (``use_bf16``)."""
    if text is None or not text.strip():
        return precisions_available(cpu)
    items = tuple(dict.fromkeys(p.strip() for p in text.split(",") if p.strip()))
    bad = [p for p in items if p not in ("fp32", "bf16")]
    if bad or not items:
        raise ValueError(f"precisions are fp32 and/or bf16, got {text!r}")
    if "bf16" in items:
        use_bf16(True, "--precisions bf16", cpu)
    return items
