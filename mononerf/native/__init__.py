"""The package's C++ CPU operators, compiled for this CPU on first use.

- ``warp_composite.cpp``: the fused warp + composite of an MPI into a view, with its backward
  (``torch.ops.mononerf_render``; Python side in ``mononerf/rendering/fused.py``);
- ``elu.cpp``: the decoder's in-place ELU (``torch.ops.mononerf_nn.elu_``; ``mononerf/models/layers.py``);
- ``simd.h``: what both share, the SIMD vector types and the vectorised exp / expm1.

They are compiled together with the C++ compiler and ninja (about a minute; cached in torch's
extension folder under a name that hashes the CPU model and its instruction set, since the build
uses ``-march=native``, so nodes of a cluster sharing one home directory each get their own build;
and the torch version, this folder's path and the sources, so a torch upgrade rebuilds and two
checkouts never load each other's library). Where they cannot be built, ``load()`` is False, one warning says why, and the callers use
their PyTorch equivalents.
"""

import hashlib
import logging
import platform
from functools import cache
from pathlib import Path

log = logging.getLogger(__name__)
HERE = Path(__file__).parent
SOURCES = (HERE / "warp_composite.cpp", HERE / "elu.cpp")
HEADERS = (HERE / "simd.h",)


def cpuinfo() -> dict[str, str]:
    """The first processor's fields of /proc/cpuinfo ("model name", "cpu family", "flags", ...;
    empty where there is no such file)."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return {}
    fields: dict[str, str] = {}
    for line in lines:
        if not line.strip():
            break
        key, _, value = line.partition(":")
        fields[key.strip()] = value.strip()
    return fields


def build_tag() -> str:
    """8 hex digits identifying a build: this CPU's model and instruction-set flags, the torch
    version, where the sources are and what they hold."""
    import torch

    info = cpuinfo()
    keys = ("model name", "flags", "Features", "CPU part")
    text = "|".join([platform.machine(), platform.processor(), *(info.get(key, "") for key in keys),
                     torch.__version__, str(HERE), *(path.read_text() for path in (*SOURCES, *HEADERS))])
    return hashlib.sha1(text.encode()).hexdigest()[:8]


@cache
def load() -> bool:
    """Whether the operators are built and registered (builds them on the first call)."""
    try:
        from torch.utils.cpp_extension import load as build

        build(
            name=f"mononerf_native_{build_tag()}",
            sources=[str(source) for source in SOURCES],
            extra_include_paths=[str(HERE)],
            extra_cflags=["-O3", "-march=native", "-fopenmp"],
            extra_ldflags=["-fopenmp"],
            is_python_module=False,
            verbose=False,
        )
    except Exception as error:  # no compiler or ninja
        log.warning("C++ CPU operators unavailable (%s: %s); using the PyTorch equivalents", type(error).__name__, error)
        return False
    return True
