"""vsrl.util.allocator: with the settings in force, a freed large buffer's pages are reused by
the next one of its size instead of being faulted in again (what every frame of a run does with
its image buffers). Counted in minor page faults, in fresh interpreters, with and without."""

from __future__ import annotations

import subprocess
import sys

import pytest

PROBE = """
import resource, sys
import numpy as np
from vsrl.util import allocator
applied = allocator.keep_large_buffers() if sys.argv[1] == "on" else False
np.ones(921600, np.uint8)  # first use: faulted in either way
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(40):
    # an iteration's buffers: a 640 x 480 rgb frame and copies of it (read-back, message
    # out, message in), every page written, all freed before the next iteration
    frames = [np.ones(921600, np.uint8) for _ in range(4)]
    del frames
print(applied, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(mode: str) -> tuple[bool, int]:
    out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True,
                         check=True).stdout.split()
    return out[0] == "True", int(out[1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_large_buffers_are_reused_once_the_settings_are_in_force():
    applied, faults_on = _faults("on")
    assert applied
    _, faults_off = _faults("off")
    pages = 921600 // 4096
    # off: glibc gives the freed frames back (to the kernel: an mmap of their own, or a trim
    # of the heap's top once more than twice its dynamic threshold is free) and faults each
    # one in again: about 40 x 4 x 225 pages
    assert faults_off > 40 * pages
    # on: the same heap memory each time
    assert faults_on < 5 * pages


def test_keep_large_buffers_is_idempotent():
    from vsrl.util import allocator

    first = allocator.keep_large_buffers()
    assert allocator.keep_large_buffers() is first
