"""Optional Numba compilation of the per-joint loops of a tick.

The hot arithmetic of a tick is written as plain Python loops over joints (see
:mod:`compiled_ik` and :mod:`controller_kernels`). Where Numba is installed, :func:`compiled`
turns them into machine code: a call then costs well under a microsecond, where the same work in
small NumPy operations costs several. Without Numba, or with ``TRAJECTORY_IK_JIT=0`` in the
environment, the same functions run as ordinary Python: slower, with the same results.

Compiled code is cached on disk (Numba's ``cache=True``: ``__pycache__`` next to the sources,
else the user's cache directory), so only the first process on a machine pays for compiling.
"""
from __future__ import annotations

import os
import warnings

ENABLED = os.environ.get('TRAJECTORY_IK_JIT', '1').strip().lower() not in (
    '0', 'false', 'no', 'off')
AVAILABLE = False
if ENABLED:
    try:
        import numba
        AVAILABLE = True
    except ImportError:   # optional: the functions run as plain Python instead
        numba = None


def compiled(signature: str):
    """Compile the decorated function for ``signature`` (a Numba signature string), if we can.

    One signature, compiled (or loaded from the cache) at import, and nothing compiled later:
    arguments of other types raise TypeError rather than stalling a control loop to compile.
    Without Numba the function is returned unchanged. Its plain Python form stays reachable as
    ``.py_func`` either way.
    """
    def decorate(function):
        return _njit(function, signature)
    return decorate


def helper(function):
    """Compile a function called only from :func:`compiled` ones (typed at their compile)."""
    return _njit(function, None)


def _njit(function, signature):
    # error_model='numpy': float division by zero gives inf/NaN as in NumPy, not an exception
    # the plain-Python form would not raise at the same place.
    if AVAILABLE:
        args = () if signature is None else (signature,)
        for cache in (True, False):   # no writable cache directory: compile every start
            try:
                return numba.njit(*args, cache=cache, nogil=True,
                                  error_model='numpy')(function)
            except Exception as exc:  # never let the accelerator stop the package importing
                failure = exc
        warnings.warn(f'trajectory_ik: Numba could not compile {function.__name__} '
                      f'({failure!r}); running it as plain Python', RuntimeWarning)
    function.py_func = function
    return function
