"""Process settings for timed numerical work: BLAS threads and the C heap.

Two effects, each measured side by side in ``odfdist bench`` (docs/benchmarks.md), decide
whether eight gain workers share two cores well:

* **BLAS threads.**  OpenBLAS threads that finish a multithreaded call keep spinning for a
  while before they sleep, so a process that did one two-thread product goes on burning a
  core the workers need.  The bench process therefore runs with one BLAS thread except for
  the non-decomposed solve it times with all of them (``blas_threads``), and each worker has
  one thread of its own.
* **The C heap.**  glibc serves blocks above its mmap threshold (128 kB at start, raised at
  run time only by what is freed; one 104-state Hamiltonian is 346 kB) by mmap and unmaps
  them when freed, so such temporaries can cost fresh page faults, dear in a VM.
  ``heap_for_large_arrays`` raises the mmap and trim thresholds (``mallopt``) so that they
  are reused from the heap (measured together with the worker settings below:
  benchmarks/tuning.py).  Elsewhere than glibc it does nothing.

Two settings for the workers: ``pin_to_cpu`` spreads them evenly over the cores, and ``batch_scheduling`` marks it CPU-bound
(Linux SCHED_BATCH), so that with more workers than cores the scheduler gives each longer
turns and fewer cache-evicting switches, while the Zenoh threads of the same process, started
before, keep the normal policy and stay prompt.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
from contextlib import contextmanager

from ...errors import InputError

M_TRIM_THRESHOLD = -1   # glibc <malloc.h>
M_MMAP_THRESHOLD = -3

#: blocks up to this size come from the heap (a 1,600-state Hamiltonian is 20 MB)
MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024
TRIM_THRESHOLD_BYTES = 256 * 1024 * 1024


def heap_for_large_arrays() -> bool:
    """Keep large temporaries on the heap (glibc ``mallopt``); True if the settings took."""
    libc = _libc()
    return libc is not None and bool(libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) \
        and bool(libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))


#: the coordinator's and the source's blocks from this size are mapped apart and unmapped when
#: freed: glibc's threshold, raised at run time by every large block freed, would otherwise keep the
#: set-up's 5 MB temporaries (n = 800) on the heap, resident for the whole run
RETURN_FROM_BYTES = 1024 * 1024


def return_large_arrays() -> bool:
    """Give large freed blocks back to the system at once (a fixed mmap threshold, ``mallopt``:
    the resident memory then follows what is live); True if the setting took."""
    libc = _libc()
    return libc is not None and bool(libc.mallopt(M_MMAP_THRESHOLD, RETURN_FROM_BYTES))


def _libc():
    """glibc with ``mallopt`` typed, or None elsewhere."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return None
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return libc


def batch_scheduling() -> bool:
    """Put the calling thread under SCHED_BATCH (Linux); True if it took."""
    policy = getattr(os, "SCHED_BATCH", None)
    if policy is None:
        return False
    try:
        os.sched_setscheduler(0, policy, os.sched_param(0))  # 0: the calling thread
    except OSError:
        return False
    return True


def pin_to_cpu(cpu: int) -> None:
    """Run this process, and the threads it starts from now on, on one CPU (Linux affinity).

    With more workers than cores the bench gives each core the same number of workers, so
    no worker migrates and no core gets one more than another.
    """
    allowed = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    if cpu not in allowed:
        raise InputError(f"--cpu: {cpu} is not one of this process's CPUs {allowed}")
    os.sched_setaffinity(0, {cpu})


@contextmanager
def blas_threads(count: int | None):
    """Run the block with ``count`` BLAS threads (None: the library's default)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=count, user_api="blas"):
        yield
