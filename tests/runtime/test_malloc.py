"""runtime.malloc: glibc's thresholds are set (and validated) from the config."""

from __future__ import annotations

import platform

import pytest

from rgs_edge.config import load_config
from rgs_edge.errors import ConfigError
from rgs_edge.runtime.config import MallocConfig
from rgs_edge.runtime.malloc import apply_malloc_tuning

glibc_only = pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")


@glibc_only
def test_thresholds_are_set_on_glibc():
    try:
        assert apply_malloc_tuning(MallocConfig(mmap_threshold_mb=16, trim_threshold_mb=24)) == {
            "mmap_threshold": 16, "trim_threshold": 24}
    finally:
        apply_malloc_tuning(MallocConfig())


def test_zero_leaves_glibc_alone():
    assert apply_malloc_tuning(MallocConfig(0, 0)) == {}


_ROUNDS = """
import resource, sys
import numpy as np
from rgs_edge.runtime.config import MallocConfig
from rgs_edge.runtime.malloc import apply_malloc_tuning
if sys.argv[1] == "tuned":
    apply_malloc_tuning(MallocConfig())
def one_round():  # a mapper step's pattern: several image-sized buffers alive at once, then freed
    bufs = [np.ones((240, 320 * 15), np.float32) for _ in range(5)]
    return sum(float(b[::64, ::64].sum()) for b in bufs)
one_round()
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    one_round()
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
"""


@glibc_only
def test_tuned_thresholds_stop_the_page_faults_of_repeated_image_buffers():
    import subprocess
    import sys

    faults = {k: int(subprocess.run([sys.executable, "-c", _ROUNDS, k], capture_output=True, text=True,
                                    check=True).stdout) for k in ("default", "tuned")}
    # 10 rounds of 5 x 4.6 MB: ~11,000 faults when every buffer is mapped in again
    assert faults["default"] > 5000
    assert faults["tuned"] < faults["default"] / 10


def test_out_of_range_is_a_config_error():
    with pytest.raises(ConfigError, match="runtime.malloc.mmap_threshold_mb"):
        load_config("cpu", ["runtime.malloc.mmap_threshold_mb=-1"])
    assert load_config("cpu", ["runtime.malloc.trim_threshold_mb=0"]).runtime.malloc.trim_threshold_mb == 0
