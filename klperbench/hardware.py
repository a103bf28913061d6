"""What this machine has: the CPU (its name, its bf16 instructions, whether oneDNN runs them on AMX),
the memory available to new processes and the torch device a run names. Read from /proc on Linux;
the config checks that refuse what the hardware cannot do are in checks.py."""

from __future__ import annotations

import os

import torch

from klperbench.errors import ConfigError


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cpu":
        return torch.device("cpu")
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ConfigError(f"device={name!r} but torch finds no CUDA device; use device=cpu or device=auto")
        return torch.device(name)
    raise ConfigError(f"device={name!r}; choose one of cpu, cuda, cuda:N, auto")


def cpu_flags() -> str:
    """/proc/cpuinfo (Linux), where the CPU's instruction-set flags are; empty where it cannot be read."""
    try:
        return open("/proc/cpuinfo").read()
    except OSError:
        return ""


def cpu_fields() -> dict[str, str]:
    """The first processor's fields in /proc/cpuinfo ('model name', 'vendor_id', 'cpu family', ...)."""
    fields: dict[str, str] = {}
    for line in cpu_flags().splitlines():
        if not line.strip():
            break
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    return fields


def cpu_name() -> str:
    """The CPU model ('model name' in /proc/cpuinfo) with its x86 family and model, which tell apart
    cores that a VM names alike ('AMD EPYC' is Zen 3, 4 or 5: family 25 or 26); else what the platform says."""
    fields = cpu_fields()
    if "model name" not in fields:
        import platform

        return platform.processor() or "unknown CPU"
    family, model = fields.get("cpu family"), fields.get("model")
    return fields["model name"] + (f" (family {family} model {model})" if family and model else "")


def cpu_has_bf16() -> bool:
    """True if the CPU executes bf16 matmuls natively (avx512_bf16 or AMX; /proc/cpuinfo on Linux)."""
    flags = cpu_flags()
    return "avx512_bf16" in flags or "amx_bf16" in flags


def onednn_cap() -> str:
    """ONEDNN_MAX_CPU_ISA (or its old name DNNL_MAX_CPU_ISA), upper-cased; ALL where neither is set."""
    return (os.environ.get("ONEDNN_MAX_CPU_ISA") or os.environ.get("DNNL_MAX_CPU_ISA") or "ALL").upper()


def onednn_uses_amx() -> bool:
    """Whether oneDNN (torch's bf16 matmuls on a CPU) runs on AMX tiles: the CPU has amx_bf16 and
    ONEDNN_MAX_CPU_ISA, if set, does not cap it below AMX."""
    cap = onednn_cap()
    return "amx_bf16" in cpu_flags() and (cap in ("ALL", "DEFAULT") or "AMX" in cap)


def amd_bf16() -> bool:
    """Whether oneDNN runs bf16 matmuls on an AMD core's avx512_bf16 (Zen 4 and later), uncapped below it.
    Measured faster than fp32 there, unlike Intel's avx512_bf16 (benchmarks/README.md, "bf16 on AMD")."""
    cap = onednn_cap()
    return (
        "AuthenticAMD" in cpu_fields().get("vendor_id", "")
        and "avx512_bf16" in cpu_flags()
        and (cap in ("ALL", "DEFAULT") or "BF16" in cap)
    )


def bf16_speed_warning(precision: str, scoring: str | None, device: torch.device) -> str | None:
    """Why bf16 may cost speed here, where a run asks for it on a CPU whose bf16 matmuls are not measured
    faster than fp32 (no AMX, and not an AMD core's avx512_bf16); else None.

    The measurements behind it (an AMX Xeon capped below AMX: slower; AMD Zen 4 and Zen 5: faster) are
    in benchmarks/README.md; elsewhere this is a reason to measure, not an error."""
    asked = [key for key, value in (("precision", precision), ("scoring_precision", scoring)) if value == "bf16"]
    if not asked or device.type != "cpu" or onednn_uses_amx() or amd_bf16():
        return None
    return (
        f"{' and '.join(f'{key}=bf16' for key in asked)} on a CPU without AMX (avx512_bf16 kernels only): on "
        "an AMX Xeon capped at avx512_core_bf16, bf16 measured slower than fp32, while AMD Zen 4 and Zen 5 "
        'run it faster (benchmarks/README.md, "bf16 on AMD"); measure this CPU before a sweep: '
        "python benchmarks/interleaved_speed.py --arms uniform,uniform:precision=bf16,klper,klper:scoring_precision=bf16"
    )


def memory_and_swap() -> int | None:
    """Bytes of memory and swap this machine has (MemTotal + SwapTotal), None if unknown: more than a
    process can reserve, so a storage above it cannot be allocated at all."""
    fields = {}
    try:
        for line in open("/proc/meminfo"):
            key, _, rest = line.partition(":")
            fields[key] = int(rest.split()[0]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return fields["MemTotal"] + fields.get("SwapTotal", 0) if "MemTotal" in fields else None


def available_memory() -> int | None:
    """Bytes of memory available to new processes (MemAvailable in /proc/meminfo), None if unknown."""
    try:
        for line in open("/proc/meminfo"):
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None
