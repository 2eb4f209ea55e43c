"""Process settings for timed work (runtime/services/tuning.py): each does what it says, and no more."""

import os
import subprocess
import sys
import threading

import pytest
from threadpoolctl import threadpool_info

from odfdist.runtime.services.tuning import (
    batch_scheduling,
    blas_threads,
    heap_for_large_arrays,
    pin_to_cpu,
)

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux scheduling and glibc")


def blas_thread_counts():
    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


def test_blas_threads_limits_inside_and_restores_after():
    before = blas_thread_counts()
    with blas_threads(1):
        assert blas_thread_counts() and set(blas_thread_counts()) == {1}
    assert blas_thread_counts() == before


@linux_only
def test_batch_scheduling_applies_to_the_calling_thread_only():
    policies = {}

    def body():
        policies["ok"] = batch_scheduling()
        policies["thread"] = os.sched_getscheduler(0)

    t = threading.Thread(target=body)
    t.start()
    t.join()
    assert policies["ok"] and policies["thread"] == os.SCHED_BATCH
    assert os.sched_getscheduler(0) != os.SCHED_BATCH  # this (the main) thread is unchanged


@linux_only
def test_pin_to_cpu_in_a_child_process():
    cpu = max(os.sched_getaffinity(0))
    code = ("import os; from odfdist.runtime.services.tuning import pin_to_cpu, heap_for_large_arrays; "
            f"pin_to_cpu({cpu}); print(sorted(os.sched_getaffinity(0)), heap_for_large_arrays())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == [f"[{cpu}]", "True"]


@linux_only
def test_pin_to_a_cpu_not_allowed_names_the_option():
    with pytest.raises(ValueError, match=r"--cpu: 4096 is not one of"):
        pin_to_cpu(4096)


@linux_only
def test_heap_setting_reports_success_on_glibc():
    # called in this process too (the settings are harmless), so that a missing symbol shows here
    assert heap_for_large_arrays() is True
