"""Which precision GCMR's and the landmarks' large computations run in on this device.

bfloat16 autocast pays only where the device multiplies bf16 matrices natively: CUDA devices with bf16
support, and CPUs with AVX512-BF16 or AMX tiles. Elsewhere torch emulates bf16 through float32 conversions
and a run is several times slower (HIRO on AntMazeU-v0 with bf16 on an AVX2-only CPU: 1.8-4.0x SB3 TD3's step
time, against 1.5-1.7x in float32). ``"auto"`` therefore picks bf16 only where it is native.
"""

from __future__ import annotations

import warnings

import torch as th

PRECISIONS = {"float32": None, "bfloat16": th.bfloat16}
"""The autocast dtype of each resolved precision (``None``: no autocast)."""
PRECISION_CHOICES = ("auto", *PRECISIONS)
"""The values of ``gcmr_precision`` and ``landmark_precision``."""


def native_bf16(device: th.device) -> bool:
    """Whether ``device`` has native bf16 matrix units (torch's own capability probes)."""
    if device.type == "cuda":
        return th.cuda.is_bf16_supported(including_emulation=False)
    if device.type == "cpu":
        return th.cpu._is_avx512_bf16_supported() or th.cpu._is_amx_tile_supported()
    return False


def bf16_capability(device: th.device) -> dict[str, object]:
    """What the benchmarks record beside each run: the device's native bf16 and, on a CPU, torch's ISA level."""
    record: dict[str, object] = {"native_bf16": native_bf16(device)}
    if device.type == "cpu":
        record["cpu_capability"] = th.backends.cpu.get_cpu_capability()
    return record


def resolve_precisions(settings: dict[str, str], device: th.device) -> dict[str, str]:
    """The precision each setting (name -> ``"auto"`` / ``"float32"`` / ``"bfloat16"``) runs in on ``device``.

    ``"auto"`` becomes ``"bfloat16"`` where bf16 is native and ``"float32"`` elsewhere. An explicit
    ``"bfloat16"`` without native bf16 still runs, with one warning for all such settings.
    """
    for name, value in settings.items():
        if value not in PRECISION_CHOICES:
            raise ValueError(f"Unknown {name}={value!r}: use one of {PRECISION_CHOICES}.")
    native = native_bf16(device)
    emulated = [name for name, value in settings.items() if value == "bfloat16" and not native]
    if emulated:
        warnings.warn(
            f"{' and '.join(emulated)}='bfloat16' on a device without native bf16 matrix units ({device}): torch "
            "emulates bf16 there and training is several times slower than in float32. Use 'auto' (bf16 only where "
            "it is native) or 'float32'.",
            stacklevel=3,
        )
    return {name: ("bfloat16" if native else "float32") if value == "auto" else value for name, value in settings.items()}
