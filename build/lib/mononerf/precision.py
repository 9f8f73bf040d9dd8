"""Mixed-precision boundaries: geometry, rendering and losses run in float32 under autocast."""

import dataclasses
import functools

import torch

HALF = (torch.float16, torch.bfloat16)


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
