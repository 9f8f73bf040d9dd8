"""Freed host memory stays mapped: a large tensor allocated again does not page-fault again."""

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc allocator settings")

SCRIPT = """
import resource
import mononerf, torch
from mononerf.allocator import keep_freed_memory
for _ in range(20):  # 64 MB: far above glibc's largest mmap threshold; the heap settles in a few rounds
    torch.ones(16 * 2**20).sum()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    torch.ones(16 * 2**20).sum()
print(keep_freed_memory(), (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 10)
"""


def faults_per_allocation(system_malloc: bool) -> tuple[bool, float]:
    env = {**os.environ, "MONONERF_SYSTEM_MALLOC": "1" if system_malloc else "0", "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True)
    applied, faults = out.stdout.split()
    return applied == "True", float(faults)


def test_large_allocations_reuse_mapped_pages():
    pages = 16 * 2**20 * 4 / os.sysconf("SC_PAGE_SIZE")
    applied, faults = faults_per_allocation(system_malloc=False)
    assert applied
    assert faults < 0.01 * pages
    # the C library's defaults map and zero-fill every page of every allocation again
    applied, faults = faults_per_allocation(system_malloc=True)
    assert not applied
    assert faults > 0.5 * pages


GIGABYTES_SCRIPT = """
import ctypes, resource
import mononerf
from mononerf.allocator import keep_freed_memory
libc = ctypes.CDLL("libc.so.6")
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, (ctypes.c_size_t,)
libc.free.argtypes, libc.memset.argtypes = (ctypes.c_void_p,), (ctypes.c_void_p, ctypes.c_int, ctypes.c_size_t)
size = 5 * 2**29  # 2.5 GB at the top of the heap, freed at once
for _ in range(2):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    block = libc.malloc(size)
    libc.memset(block, 1, size)
    libc.free(block)
print(keep_freed_memory(), resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def test_gigabytes_freed_at_once_stay_mapped():
    """More than 2 GB freed at the top of the heap at once (as a batch-4 training step at 256², 64 planes
    does) stays mapped: the largest finite trim threshold ``mallopt`` takes, 2**31 - 1, gives it back."""
    out = subprocess.run([sys.executable, "-c", GIGABYTES_SCRIPT], capture_output=True, text=True, check=True)
    applied, faults = out.stdout.split()
    assert applied == "True"
    assert int(faults) < 0.01 * 5 * 2**29 / os.sysconf("SC_PAGE_SIZE")
