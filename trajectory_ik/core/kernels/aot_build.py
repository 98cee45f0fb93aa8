"""Build :mod:`trajectory_ik.core.kernels.aot`, the kernels compiled ahead of time (numba.pycc).

    python -m trajectory_ik.core.kernels.aot_build [OUTPUT_DIRECTORY]

compiles every ``@compiled`` function of :data:`.jit.KERNEL_MODULES` with its signature into
one extension module, plus ``source_hash()``, the hash of the sources it was built from, so
that :mod:`.jit` never loads a module built from other sources. The output directory defaults
to this package's directory (an in-place build, as ``make venv`` does); ``setup.py`` passes its
build directory, where an in-place module built from the same sources is copied rather than
compiled again. The module is written under a temporary name and renamed into place, so a
process importing the package meanwhile sees either the old module or the new one.

Needs Numba and a C compiler; exits with status 1 and one sentence where it cannot build (the
kernels then run through Numba's JIT, or as plain Python).
"""
from __future__ import annotations

import importlib
import os
import shutil
import subprocess
import sys
import tempfile
from typing import Optional
import warnings

PACKAGE = 'trajectory_ik.core.kernels'


def build(output_directory: str) -> str:
    """Compile the AOT module into ``output_directory``; return its path.

    Runs in a process whose kernels are in the ``'build'`` form (``TRAJECTORY_IK_JIT=build``
    from the start: helpers through Numba, the exports plain, for numba.pycc).
    """
    jit = importlib.import_module(f'{PACKAGE}.jit')
    if jit.BACKEND != 'build':
        raise RuntimeError('aot_build.build needs TRAJECTORY_IK_JIT=build before the kernels '
                           'are imported')
    reused = reuse_in_place(jit, output_directory)   # before the kernels' helpers compile
    if reused is not None:
        return reused
    for name in jit.KERNEL_MODULES:
        importlib.import_module(f'{PACKAGE}.{name}')
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')   # numba.pycc's pending deprecation
        from numba.core import compiler
        from numba.pycc import CC
        from numba.pycc import compiler as pycc_compiler

    class Flags(compiler.Flags):
        """Exports compiled as the JIT compiles them: float division by zero gives inf/NaN."""

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.error_model = 'numpy'
    pycc_compiler.Flags = Flags

    module_name = jit.AOT_MODULE.rsplit('.', 1)[-1]
    cc = CC(module_name, source_module=jit)
    for export, signature, function in jit.EXPORTS:
        cc.export(export, signature)(function)
    built_from = jit.SOURCE_HASH

    def source_hash():   # the hash, a constant in the machine code
        return built_from
    cc.export('source_hash', 'int64()')(source_hash)
    os.makedirs(output_directory, exist_ok=True)
    scratch = tempfile.mkdtemp(prefix='trajectory_ik_aot_', dir=output_directory)
    try:
        cc.output_dir = scratch
        cc.compile()
        target = os.path.join(output_directory, cc.output_file)
        os.replace(os.path.join(scratch, cc.output_file), target)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return target


def reuse_in_place(jit, output_directory: str) -> Optional[str]:
    """The in-place module copied into ``output_directory``, if built from these sources.

    ``make venv`` builds it next to the sources; a ``colcon build`` of the same tree then
    copies it instead of compiling it again (20 s here, 80 s for a whole build on a loaded
    machine). Returns the copy's path, or None (no such module, a stale one, or the in-place
    build itself).
    """
    module, _ = jit.load_aot(jit.AOT_MODULE, jit.SOURCE_HASH)
    if module is None:
        return None
    source = os.path.abspath(module.__file__)
    target = os.path.join(os.path.abspath(output_directory), os.path.basename(source))
    if target == source:
        return None
    os.makedirs(output_directory, exist_ok=True)
    scratch = target + '.partial'
    shutil.copy2(source, scratch)
    os.replace(scratch, target)
    return target


def main(argv=None) -> int:
    """Build into ``argv[0]`` (default: next to this file); 0 on success, else 1."""
    argv = sys.argv[1:] if argv is None else argv
    if os.environ.get('TRAJECTORY_IK_JIT') != 'build':
        # Importing this module imported the package, and with it the kernels in their
        # ordinary form: build in a fresh process that chooses the build form from the start.
        return subprocess.call([sys.executable, '-m', __spec__.name] + argv,
                               env={**os.environ, 'TRAJECTORY_IK_JIT': 'build'})
    output = argv[0] if argv else os.path.dirname(os.path.abspath(__file__))
    try:
        path = build(output)
    except Exception as exc:  # no Numba, no compiler, ...: one sentence, the JIT takes over
        print(f'trajectory_ik: the ahead-of-time kernels were not built: {exc!r}',
              file=sys.stderr)
        return 1
    print(f'trajectory_ik: built {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
