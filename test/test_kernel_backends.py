"""The kernels' three forms (ahead-of-time, Numba JIT, plain Python): chosen right, same results.

This process runs the kernels in the form make venv leaves (the ahead-of-time module where it
was built); the kernel tests run here once more in each other form, as separate pytest runs
with ``TRAJECTORY_IK_JIT`` set, so every form is checked against the reference (SVD) step and
Pinocchio. And the controller's modules load none of what it does not use.
"""
import importlib.util
import json
import os
from pathlib import Path
import subprocess
import sys

import pytest

from trajectory_ik.core.kernels import jit

ROOT = Path(__file__).resolve().parents[1]
KERNEL_TESTS = ['test/test_differential_ik.py', 'test/test_chain_kinematics.py',
                'test/test_controller_kernels.py', 'test/test_pair_bounds.py']
# What the controller must not load: the URDF library's mesh stack, and Numba with the AOT
# module in place.
HEAVY = ('yourdfpy', 'trimesh', 'scipy', 'networkx', 'pybullet')


def run_python(code: str, **env) -> str:
    result = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True,
                            text=True, timeout=120, env={**os.environ, **env})
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


def aot_built() -> bool:
    return jit.load_aot(jit.AOT_MODULE, jit.SOURCE_HASH)[0] is not None


def test_the_controller_loads_only_what_it_uses():
    out = run_python('import json, sys\n'
                     'import trajectory_ik.ros.ik_controller.node\n'
                     'from trajectory_ik.core.kernels import jit\n'
                     'print(json.dumps([jit.BACKEND, sorted(m for m in sys.modules\n'
                     '                  if m.split(".")[0] in %r + ("numba", "llvmlite"))]))'
                     % (HEAVY,))
    backend, loaded = json.loads(out)
    assert not set(loaded) & set(HEAVY), loaded
    if aot_built():
        assert backend == 'aot' and loaded == [], (backend, loaded)


@pytest.mark.parametrize('setting, backend', [('jit', 'jit'), ('0', 'python')])
def test_the_kernel_tests_pass_in_every_other_form(setting, backend):
    """TRAJECTORY_IK_JIT=jit (Numba, skipping the AOT module) and =0 (plain Python)."""
    if backend == 'jit' and importlib.util.find_spec('numba') is None:
        pytest.skip('Numba is not installed')
    out = run_python('from trajectory_ik.core.kernels import jit; print(jit.BACKEND)',
                     TRAJECTORY_IK_JIT=setting)
    assert out.strip() == backend
    result = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider']
                            + KERNEL_TESTS, cwd=ROOT, capture_output=True, text=True,
                            timeout=600, env={**os.environ, 'TRAJECTORY_IK_JIT': setting})
    assert result.returncode == 0, result.stdout[-5000:] + result.stderr[-2000:]
    assert ' passed' in result.stdout and ' failed' not in result.stdout


def test_a_missing_or_stale_module_is_not_loaded(tmp_path, monkeypatch):
    (tmp_path / 'stale_kernels.py').write_text('def source_hash():\n    return 12345\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    module, reason = jit.load_aot('stale_kernels', jit.SOURCE_HASH)
    assert module is None and 'stale' in reason
    module, reason = jit.load_aot('no_such_kernels_module', jit.SOURCE_HASH)
    assert module is None and 'no ahead-of-time module' in reason
    assert jit.source_hash() == jit.SOURCE_HASH   # the sources are what this process loaded


def test_a_build_elsewhere_copies_the_in_place_module_built_from_the_same_sources(tmp_path):
    """``setup.py build_ext`` (colcon) in a tree ``make venv`` built: no second compile."""
    if not aot_built():
        pytest.skip(f'no up-to-date ahead-of-time module in place ({jit.describe()})')
    in_place = Path(jit.load_aot(jit.AOT_MODULE, jit.SOURCE_HASH)[0].__file__)
    result = subprocess.run([sys.executable, '-m', 'trajectory_ik.core.kernels.aot_build',
                             str(tmp_path)], cwd=ROOT, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    built = tmp_path / in_place.name
    assert str(built) in result.stdout and built.read_bytes() == in_place.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == [in_place.name]


def test_a_kernel_missing_from_the_module_runs_as_plain_python():
    """A kernel module left out of KERNEL_MODULES warns, and still runs (as plain Python)."""
    if jit.BACKEND != 'aot':
        pytest.skip(f'no ahead-of-time module in use here ({jit.describe()})')

    def unlisted(x):
        return x + 1.0
    with pytest.warns(RuntimeWarning, match='not in the ahead-of-time module'):
        kernel = jit.compiled('float64(float64)')(unlisted)
    assert kernel is unlisted and kernel(1.0) == 2.0


def test_numbas_cache_of_the_kernels_is_dropped_when_any_kernel_source_changes(tmp_path):
    """One module's cache would keep another's inlined helpers: the cache goes as a whole."""
    cached = [tmp_path / name for name in ('safe_step.safe_step-60.py311.nbi',
                                           'safe_step.safe_step-60.py311.1.nbc')]
    other = tmp_path / 'unrelated.f-1.py311.nbi'
    for path in cached + [other]:
        path.write_text('machine code')
    assert jit.drop_stale_cache(str(tmp_path))   # no stamp yet: built from unknown sources
    assert not any(path.exists() for path in cached) and other.exists()
    cached[0].write_text('machine code')
    assert not jit.drop_stale_cache(str(tmp_path))   # stamped with these sources: kept
    assert cached[0].exists()
    (tmp_path / 'trajectory_ik_kernels.source_hash').write_text('12345')
    assert jit.drop_stale_cache(str(tmp_path)) and not cached[0].exists()
