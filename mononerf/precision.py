"""Mixed-precision boundaries: the depth backbone, the pose encoder, the disparity heads, geometry,
rendering and losses run in float32 under autocast; the disparity and MPI decoders' convolutions in
its lower precision."""

import dataclasses
import functools
import logging

import torch

log = logging.getLogger(__name__)
HALF = (torch.float16, torch.bfloat16)


def cpu_runs_bf16_natively() -> bool:
    """Whether oneDNN has bf16 instructions on this CPU (AVX512-BF16 or AMX); elsewhere it emulates them."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):  # a build without oneDNN
        return False


def warn_if_bf16_is_emulated(precision: str, on_cpu: bool) -> bool:
    """Log a warning when bf16 autocast (``precision`` as Lightning's, e.g. ``bf16-mixed``) would run on
    a CPU without bf16 instructions; True if it warned."""
    if "bf16" not in str(precision) or not on_cpu or cpu_runs_bf16_natively():
        return False
    log.warning(
        "precision=%s on a CPU without bf16 instructions (AVX512-BF16 / AMX): oneDNN emulates them, "
        "many times slower than float32 (docs/benchmarks.md); use precision=32 on this machine",
        precision,
    )
    return True


def to_float32(value):
    """``value`` with half-precision tensors (also inside dataclasses, lists and tuples) cast to float32."""
    if torch.is_tensor(value):
        return value.float() if value.dtype in HALF else value
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        fields = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
        cast = {name: to_float32(v) for name, v in fields.items()}
        if all(cast[name] is fields[name] for name in fields):
            return value  # unchanged: keep the object (and what it has cached)
        return dataclasses.replace(value, **cast)
    if isinstance(value, (list, tuple)):
        return type(value)(to_float32(v) for v in value)
    return value


def full_precision(fn):
    """Run ``fn`` with autocast disabled and half-precision tensor arguments cast to float32."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with torch.autocast("cpu", enabled=False), torch.autocast("cuda", enabled=False):
            return fn(*to_float32(args), **{k: to_float32(v) for k, v in kwargs.items()})

    return wrapper
