"""Silencing what PyBullet's C++ prints (its build banner, inertia warnings while loading).

For programs with output of their own (the demo's table): PyBullet writes straight to the
process's file descriptors, which only a redirection at that level stops. Here, not in
``trajectory_ik.sim``, whose import loads PyBullet.
"""
from __future__ import annotations

import contextlib
import os
import sys


@contextlib.contextmanager
def quiet_c_output():
    """Send file descriptors 1 and 2 to /dev/null for the block (Python's streams flushed)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved + [null]:
            os.close(fd)
