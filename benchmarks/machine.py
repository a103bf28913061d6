"""What machine a benchmark ran on: every speed figure is printed with it."""

from __future__ import annotations

from klperbench.hardware import cpu_name


def cpu_model() -> str:
    """The CPU model from /proc/cpuinfo and the kernels its bf16 matmuls run on (speed figures are
    only comparable on the same model; bf16's gain depends on AMX, docs/speed.md and benchmarks/README.md)."""
    return f"{cpu_name()} (bf16 matmuls: {bf16_kernels()})"


def bf16_kernels() -> str:
    """AMX, avx512_bf16 without AMX (the CPU lacks it or ONEDNN_MAX_CPU_ISA caps it), or none."""
    from klperbench.hardware import cpu_has_bf16, onednn_uses_amx

    if onednn_uses_amx():
        return "AMX"
    return "avx512_bf16, no AMX" if cpu_has_bf16() else "none, no bf16 instructions"
