"""The precision of the student's matrix products: the one place ``--precision`` is decided.

``fp32`` computes everything in float32. ``bf16`` rounds the operands of the products that carry
the FLOPs (the LSTM's input projection and recurrent products, forward and backward, in acting and
in PPO) to bfloat16 and accumulates them in float32; weights, Adam's state, the LSTM cell state,
nonlinearities, losses, advantages and every score the population sees stay float32
(:mod:`evo_ued.student.products`). ``auto`` is ``bf16`` where the device executes bf16 dot products
natively (a CPU with AVX512_BF16 or AMX, a CUDA GPU that supports bf16) and ``fp32`` elsewhere.
"""

from __future__ import annotations

import functools
import platform

PRECISIONS = ("fp32", "bf16", "auto")
# /proc/cpuinfo flags of x86 CPUs that multiply bf16 natively (Arm's is "bf16").
X86_BF16_FLAGS = frozenset({"avx512_bf16", "amx_bf16"})


class PrecisionError(ValueError):
    """A precision this device cannot run; the message is one line naming what is allowed."""


def check_spec(spec: str) -> None:
    """A syntax check that imports nothing (config validation runs before torch is needed)."""
    if spec not in PRECISIONS:
        raise PrecisionError(f"unknown precision {spec!r}; allowed: {', '.join(PRECISIONS)}")


@functools.lru_cache(maxsize=1)
def cpu_flags() -> frozenset[str]:
    """This CPU's feature flags as Linux lists them (empty where /proc/cpuinfo does not exist)."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() in ("flags", "Features"):
                    return frozenset(value.split())
    except OSError:
        pass
    return frozenset()


def native_bf16(device) -> bool:
    """Whether ``device`` (a ``torch.device``) executes bf16 dot products in hardware."""
    if device.type == "cuda":
        import torch

        return bool(torch.cuda.is_bf16_supported())
    if device.type != "cpu":
        return False
    flags = cpu_flags()
    if platform.machine().lower() in ("x86_64", "amd64"):
        return bool(flags & X86_BF16_FLAGS)
    return "bf16" in flags


def resolve(spec: str, device) -> str:
    """``fp32`` or ``bf16``: what ``spec`` means on ``device``."""
    check_spec(spec)
    if spec == "auto":
        return "bf16" if native_bf16(device) else "fp32"
    return spec


def describe(precision: str, device) -> str:
    """How a run's banner names its precision: emulated bf16 says so (same numbers, fp32's speed)."""
    if precision == "bf16" and not native_bf16(device):
        return "bf16 (emulated: this CPU has no native bf16 products; the numbers of native bf16, the speed of fp32)"
    return precision


def for_student(spec: str, backend: str, device) -> str:
    """The precision a student of ``backend`` (``fast`` or ``reference``, resolved) computes in on
    ``device``. The reference backend's bf16 is ``torch.autocast``, whose CPU LSTM exists only where
    oneDNN has native bf16; the fast backend emulates bf16 on any CPU."""
    precision = resolve(spec, device)
    if precision == "bf16" and backend == "reference" and device.type == "cpu" and not native_bf16(device):
        raise PrecisionError("--precision bf16 with --backend reference needs a CPU with native bf16 "
                             "(AVX512_BF16 or AMX) for oneDNN's bf16 LSTM; this one has none: use --backend fast "
                             "(bf16 emulated) or --precision fp32")
    return precision
