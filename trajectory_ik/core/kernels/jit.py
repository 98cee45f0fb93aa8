"""The kernels' three forms from one source: ahead-of-time compiled, Numba JIT, plain Python.

The hot arithmetic of a tick is written as plain Python loops over joints (the modules in
:data:`KERNEL_MODULES`). Each function decorated with :func:`compiled` becomes, at import, the
first of these that is available (:data:`BACKEND` says which):

``'aot'``
    its machine code in :mod:`trajectory_ik.core.kernels.aot`, an extension module that
    numba.pycc builds from these same sources (``make venv``; ``setup.py build_ext``, so
    ``colcon build`` where Numba is installed; :mod:`.aot_build`). It is used only if it was
    built from exactly the sources here (:data:`SOURCE_HASH`, baked into it), and Numba is then
    not imported at all: a process saves the memory and start-up time of Numba and LLVM.
``'jit'``
    compiled by Numba at import, from its on-disk cache after the first time
    (``__pycache__`` next to the sources, else the user's cache directory).
``'python'``
    the function itself: slower, with the same results.

``TRAJECTORY_IK_JIT=0`` (or false/no/off) in the environment forces ``'python'``,
``TRAJECTORY_IK_JIT=jit`` skips the AOT module. :func:`python_form` gives the plain-Python form
of any kernel whatever the backend, for tests that compare the forms.
"""
from __future__ import annotations

import functools
import hashlib
import importlib
import os
import sys
import types
import warnings

#: The modules whose @compiled functions make up the kernels (and the AOT module).
KERNEL_MODULES = ('chain', 'ik_step', 'least_distance', 'pair_bounds', 'safe_step', 'tick',
                  'trajectory_sample')
#: The AOT extension module's name.
AOT_MODULE = 'trajectory_ik.core.kernels.aot'
_HERE = os.path.dirname(os.path.abspath(__file__))


def source_hash() -> int:
    """A 63-bit hash of the kernel sources (and of how they are compiled) as they are now."""
    digest = hashlib.sha256()
    for name in KERNEL_MODULES + ('jit', 'aot_build'):
        with open(os.path.join(_HERE, name + '.py'), 'rb') as handle:
            digest.update(handle.read())
    return int.from_bytes(digest.digest()[:8], 'little') >> 1


def load_aot(module_name: str, expected_hash: int):
    """The AOT extension module, or ``(None, why not)`` if it is missing or stale.

    Returns ``(module, reason)``; ``module`` is None unless it exists and its
    ``source_hash()`` is ``expected_hash``.
    """
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        return None, f'no ahead-of-time module ({exc})'
    built_from = getattr(module, 'source_hash', lambda: None)()
    if built_from != expected_hash:
        return None, ('the ahead-of-time module is stale (built from other kernel sources); '
                      'make venv rebuilds it')
    return module, f'ahead-of-time module {module.__file__}'


def _choose_backend() -> tuple:
    """``(backend, AOT module or None, reason)`` from the environment and what is installed."""
    setting = os.environ.get('TRAJECTORY_IK_JIT', '1').strip().lower()
    if setting in ('0', 'false', 'no', 'off'):
        return 'python', None, 'TRAJECTORY_IK_JIT=0'
    if setting == 'build':   # aot_build: helpers through Numba, exports left to numba.pycc
        return 'build', None, 'building the ahead-of-time module'
    reason = 'TRAJECTORY_IK_JIT=jit'
    if setting != 'jit':
        module, reason = load_aot(AOT_MODULE, SOURCE_HASH)
        if module is not None:
            return 'aot', module, reason
    try:
        importlib.import_module('numba')
    except ImportError:   # optional: the functions run as plain Python instead
        return 'python', None, reason + '; Numba is not installed'
    return 'jit', None, reason + '; Numba compiles at import (cached)'


SOURCE_HASH = source_hash()
#: 'aot', 'jit' or 'python': what the @compiled functions of this process are.
BACKEND, _AOT, BACKEND_REASON = _choose_backend()
#: Whether the kernels run as machine code (AOT or JIT).
AVAILABLE = BACKEND in ('aot', 'jit')
if BACKEND in ('jit', 'build'):
    import numba
else:
    numba = None


def drop_stale_cache(directory: str = os.path.join(_HERE, '__pycache__')) -> bool:
    """Remove Numba's cached kernels in ``directory`` if they were built from other sources.

    Kernels inline helpers of other kernel modules (``safe_step`` those of ``pair_bounds`` and
    ``least_distance``, ``ik_step`` those of ``chain``), but Numba's cache checks only each
    function's own file: one edited module would leave the others' machine code stale. So the
    cache is kept for :data:`SOURCE_HASH` (a stamp file beside it) and dropped as a whole when
    that changes. Returns whether anything was dropped.
    """
    stamp = os.path.join(directory, 'trajectory_ik_kernels.source_hash')
    try:
        with open(stamp, encoding='ascii') as handle:
            if handle.read().strip() == str(SOURCE_HASH):
                return False
    except OSError:
        pass
    dropped = False
    try:
        for name in os.listdir(directory):
            if name.split('.', 1)[0] in KERNEL_MODULES and name.endswith(('.nbi', '.nbc')):
                os.remove(os.path.join(directory, name))
                dropped = True
        with open(stamp, 'w', encoding='ascii') as handle:
            handle.write(str(SOURCE_HASH))
    except OSError:   # no cache here (Numba then caches elsewhere, or not at all)
        pass
    return dropped


if BACKEND == 'jit':
    drop_stale_cache()

#: (export name, Numba signature, Python function) of every @compiled function, for aot_build.
EXPORTS = []
# Each kernel (the id of the object callers hold: they live as long as their modules) -> the
# Python function it was made from.
_ORIGINALS: dict = {}


def describe() -> str:
    """One sentence: which form the kernels run in, and why."""
    return f'trajectory_ik kernels: {BACKEND} ({BACKEND_REASON})'


def export_name(function) -> str:
    """The name of ``function`` in the AOT module: ``<kernel module>__<function>``."""
    return function.__module__.rsplit('.', 1)[-1] + '__' + function.__name__


def compiled(signature: str):
    """Compile the decorated function for ``signature`` (a Numba signature string), if we can.

    One signature, compiled ahead of time or at import, and nothing compiled later: with
    Numba, arguments of other types raise TypeError rather than stalling a control loop to
    compile. The AOT form checks types less (it trusts array dimensions and dtypes), so public
    functions check their arguments before calling a kernel. The plain Python function stays
    reachable as ``.py_func`` in every form.
    """
    def decorate(function):
        EXPORTS.append((export_name(function), signature, function))
        if BACKEND == 'aot' and hasattr(_AOT, export_name(function)):
            kernel = functools.partial(getattr(_AOT, export_name(function)))
            kernel.py_func = function
        elif BACKEND == 'aot':   # a kernel module not in KERNEL_MODULES, so not built
            warnings.warn(f'trajectory_ik: {export_name(function)} is not in the ahead-of-time '
                          'module (is its module in jit.KERNEL_MODULES?); running it as plain '
                          'Python', RuntimeWarning)
            kernel = function
            kernel.py_func = function
        elif BACKEND == 'jit':
            kernel = _njit(function, signature)
        else:
            kernel = function
            kernel.py_func = function
        _ORIGINALS[id(kernel)] = function
        return kernel
    return decorate


def helper(function=None, *, inline: bool = False):
    """Compile a function called only from :func:`compiled` ones (typed at their compile).

    ``@helper(inline=True)`` for a small one called in loops: Numba then inlines it into its
    callers and drops the reference counting of the arrays it is passed.
    """
    def decorate(function):
        kernel = (_njit(function, None, inline) if BACKEND in ('jit', 'build')
                  else function)
        _ORIGINALS[id(kernel)] = function
        return kernel
    return decorate if function is None else decorate(function)


def _njit(function, signature, inline: bool = False):
    # error_model='numpy': float division by zero gives inf/NaN as in NumPy (aot_build
    # compiles the same way).
    args = () if signature is None else (signature,)
    options = {'inline': 'always'} if inline else {}
    for cache in (True, False):   # no writable cache directory: compile every start
        try:
            return numba.njit(*args, cache=cache, nogil=True, error_model='numpy',
                              **options)(function)
        except Exception as exc:  # never let the accelerator stop the package importing
            failure = exc
    warnings.warn(f'trajectory_ik: Numba could not compile {function.__name__} '
                  f'({failure!r}); running it as plain Python', RuntimeWarning)
    function.py_func = function
    return function


_PLAIN_NAMESPACES: dict = {}


def python_form(kernel):
    """The plain-Python form of a kernel: it, and every kernel it calls, run uncompiled.

    Whatever :data:`BACKEND` is (a Numba-compiled kernel's ``py_func`` would still call the
    compiled helpers).
    """
    function = _ORIGINALS.get(id(kernel), kernel)
    return _plain_namespace(function.__module__)[function.__name__]


def _plain_namespace(module_name: str) -> dict:
    """A copy of a kernel module's globals where every kernel is its plain-Python form."""
    namespace = _PLAIN_NAMESPACES.get(module_name)
    if namespace is None:
        namespace = _PLAIN_NAMESPACES[module_name] = dict(vars(sys.modules[module_name]))
        for name, value in list(namespace.items()):
            original = _ORIGINALS.get(id(value))
            if original is None:
                continue
            if original.__module__ == module_name:
                namespace[name] = types.FunctionType(original.__code__, namespace, name,
                                                     original.__defaults__)
            else:
                namespace[name] = python_form(value)
    return namespace
