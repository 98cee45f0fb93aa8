"""What C and C++ libraries print, caught: urdfdom's parse errors, PyBullet's importer.

Those libraries write straight to the process's file descriptors 1 and 2 (urdfdom through
console_bridge, PyBullet's importer through printf), which Python's own streams never see and
a newcomer reads as an error of ours. :func:`captured_c_output` sends them into a temporary
file for the block and hands back what was said, for the one sentence an error needs.

The redirection is process-wide: use it where no other thread writes (start-up).
"""
from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import tempfile
from typing import Iterator, List

# fflush(NULL): C stdio buffers are flushed into the redirected descriptors.
_LIBC = ctypes.CDLL(None)


@contextlib.contextmanager
def captured_c_output() -> Iterator[List[str]]:
    """Send what C code prints to file descriptors 1 and 2 into a temporary file meanwhile.

    Yields a list that, on leaving, holds the captured text (one string). Python's own
    ``sys.stdout``/``sys.stderr`` are flushed before, so nothing of ours is swallowed; C stdio
    buffers are flushed before the descriptors are restored, so nothing leaks out later
    (PyBullet's import banner, still buffered, goes with it).
    """
    captured: List[str] = []
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, ValueError):   # replaced or closed streams
            pass
    with tempfile.TemporaryFile() as sink:
        saved = [os.dup(1), os.dup(2)]
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            yield captured
        finally:
            _LIBC.fflush(None)
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for descriptor in saved:
                os.close(descriptor)
            sink.seek(0)
            captured.append(sink.read().decode('utf-8', errors='replace'))
