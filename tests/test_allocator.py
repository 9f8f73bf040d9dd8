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
