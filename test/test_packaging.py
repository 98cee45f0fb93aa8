"""The ``ros2 run`` contract after a real install: colcon builds the package into a prefix.

``ros2 run trajectory_ik <exe>`` finds the package's prefix in the ament index
(``AMENT_PREFIX_PATH``) and runs ``<prefix>/lib/trajectory_ik/<exe>``; the nodes find their
URDFs and parameter files under ``<prefix>/share/trajectory_ik``. There is no ``ros2`` command
here, so these tests make the same look-ups themselves, in fresh processes whose environment
is what sourcing the install's setup script gives.
"""
import importlib.util
import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys

import pytest

from conftest import spin_until
from test_processes import assert_clean_exit
from test_processes import get_parameter
from test_processes import NodeProcess
from test_processes import READY_LINES

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = 'trajectory_ik'
SOURCES = ('package.xml', 'setup.py', 'setup.cfg', 'resource', PACKAGE, 'config', 'urdf')
EXECUTABLES = ('ik_controller', 'arm_sim')
INSTALLED = EXECUTABLES + ('arm_view',)   # arm_view serves a port: started in test_arm_view
VENV_BIN = Path(sys.executable).parent      # the venv's bin: colcon and the interpreter
# One worker builds the workspace, and runs every test of it (make test: --dist loadgroup).
pytestmark = pytest.mark.xdist_group('colcon_workspace')
BUILD_TIMEOUT_S = 120.0
# What a workspace's environment may carry in from outside; the tests set these themselves.
OUTSIDE = ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'PYTHONPATH', 'CMAKE_PREFIX_PATH',
           'COLCON_CURRENT_PREFIX')


def clean_environment():
    env = {k: v for k, v in os.environ.items() if k not in OUTSIDE}
    env['PATH'] = os.pathsep.join([str(VENV_BIN), env.get('PATH', '')])
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return env


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """Build and install this package with colcon, isolated layout, in a new workspace."""
    root = tmp_path_factory.mktemp('colcon_ws')
    source = root / 'src' / PACKAGE
    source.mkdir(parents=True)
    ignore = shutil.ignore_patterns('__pycache__', '*.pyc', '*.egg-info')
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, source / name, ignore=ignore)
        else:
            shutil.copy2(path, source / name)
    colcon = VENV_BIN / 'colcon'
    assert colcon.exists(), f'colcon is not installed in {VENV_BIN} (requirements.txt pins it)'
    env = clean_environment()
    env['COLCON_HOME'] = str(root / 'colcon_home')      # no user defaults or mixins
    command = [str(colcon), '--log-base', str(root / 'log'), 'build',
               '--base-paths', 'src', '--build-base', 'build', '--install-base', 'install',
               '--event-handlers', 'console_direct-', 'console_start_end-']
    try:
        result = subprocess.run(command, cwd=root, env=env, stdin=subprocess.DEVNULL,
                                capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f'colcon build took over {BUILD_TIMEOUT_S} s:\n{exc.stdout}\n{exc.stderr}')
    assert result.returncode == 0, f'colcon build failed:\n{result.stdout}\n{result.stderr}'
    yield root
    shutil.rmtree(root, ignore_errors=True)


@pytest.fixture(scope='module')
def prefix(workspace):
    """Return the package's install prefix: colcon's default, isolated layout."""
    path = workspace / 'install' / PACKAGE
    assert path.is_dir(), sorted(str(p) for p in (workspace / 'install').iterdir())
    return path


@pytest.fixture(scope='module')
def sourced_environment(workspace):
    """Return the environment after ``source install/setup.bash`` in bash."""
    script = workspace / 'install' / 'setup.bash'   # written by colcon-bash, as on Jazzy
    assert script.exists(), 'colcon wrote no install/setup.bash'
    dump = 'import json, os; print(json.dumps(dict(os.environ)))'
    result = subprocess.run(
        ['bash', '-c', 'source "$1" && exec "$2" -c "$3"', 'bash', str(script),
         sys.executable, dump],
        cwd=workspace, env=clean_environment(), stdin=subprocess.DEVNULL,
        capture_output=True, text=True, timeout=30.0)
    assert result.returncode == 0, f'sourcing {script} failed:\n{result.stdout}{result.stderr}'
    return json.loads(result.stdout)


def manual_environment(prefix):
    """Set by hand what sourcing sets: the ament index and the package's site-packages."""
    env = clean_environment()
    site = prefix / 'lib' / f'python{sys.version_info.major}.{sys.version_info.minor}'
    env['AMENT_PREFIX_PATH'] = str(prefix)
    env['PYTHONPATH'] = str(site / 'site-packages')
    return env


LOOKUP = """
import json, os
from ament_index_python.packages import get_package_prefix, get_package_share_directory
import trajectory_ik
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core.resources import own_share_directory
print(json.dumps({
    'prefix': get_package_prefix('trajectory_ik'),
    'share': get_package_share_directory('trajectory_ik'),
    'module': trajectory_ik.__file__,
    'bundled_share': own_share_directory(),
    'default_urdf': bundled.urdf_path(),
}))
"""


def look_up(env, cwd):
    """Ask a fresh interpreter where the package is (``cwd`` away from the source tree)."""
    result = subprocess.run([sys.executable, '-c', LOOKUP], env=env, cwd=cwd,
                            stdin=subprocess.DEVNULL, capture_output=True, text=True,
                            timeout=60.0)
    assert result.returncode == 0, result.stdout + result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.fixture(scope='module', params=['sourced', 'manual'])
def installed_environment(request, prefix, sourced_environment):
    """Give the environment the installed package runs in: sourced, or set by hand."""
    if request.param == 'sourced':
        return dict(sourced_environment)
    return manual_environment(prefix)


def test_setup_script_puts_the_prefix_on_the_ament_index(sourced_environment, prefix):
    ament = sourced_environment.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    assert str(prefix) in ament, sourced_environment.get('AMENT_PREFIX_PATH')
    python = sourced_environment.get('PYTHONPATH', '').split(os.pathsep)
    assert any(p.startswith(str(prefix)) and p.endswith('site-packages') for p in python), \
        sourced_environment.get('PYTHONPATH')


def test_ament_index_resolves_the_install_prefix(installed_environment, prefix):
    found = look_up(installed_environment, cwd=prefix)
    assert Path(found['prefix']) == prefix
    assert Path(found['share']) == prefix / 'share' / PACKAGE
    assert Path(found['module']).is_relative_to(prefix), 'the source tree was imported'
    assert Path(found['bundled_share']) == prefix / 'share' / PACKAGE
    assert Path(found['default_urdf']) == prefix / 'share' / PACKAGE / 'urdf' / 'arm7.urdf'


@pytest.mark.parametrize('executable', INSTALLED)
def test_executables_are_where_ros2_run_looks(prefix, executable):
    path = prefix / 'lib' / PACKAGE / executable
    assert path.is_file(), sorted(p.name for p in (prefix / 'lib').rglob('*'))
    assert os.access(path, os.X_OK), f'{path} is not executable'
    interpreter = path.read_text().splitlines()[0]
    assert interpreter.startswith('#!') and os.access(interpreter[2:].split()[0], os.X_OK), \
        interpreter


KERNELS = """
import importlib
import numpy as np
from trajectory_ik.core.kernels import jit
module = importlib.import_module(jit.AOT_MODULE)
out = np.empty(3)
module.tick__hand_displacement(np.ones(3), np.zeros(3), np.zeros(3), 1.0, 10.0, False, 0.5, 1.0,
                               out)
print(jit.BACKEND, module.__file__, module.source_hash() == jit.SOURCE_HASH, out.tolist())
"""


def test_the_build_compiled_the_kernels_and_the_install_runs_them(installed_environment,
                                                                  prefix):
    """The colcon build (setup.py's build_ext) compiled the kernels from these sources."""
    if importlib.util.find_spec('numba') is None:
        pytest.skip('Numba is not installed: setup.py builds without the AOT module')
    result = subprocess.run([sys.executable, '-c', KERNELS], env=installed_environment,
                            cwd=prefix, stdin=subprocess.DEVNULL, capture_output=True,
                            text=True, timeout=60.0)
    assert result.returncode == 0, result.stdout + result.stderr
    backend, module, same, values = result.stdout.split(maxsplit=3)
    assert backend == 'aot', result.stdout + result.stderr
    assert Path(module).is_relative_to(prefix), module
    assert same == 'True'
    assert json.loads(values) == [1.0, 1.0, 1.0]


def test_share_holds_package_xml_configs_and_urdfs(prefix):
    share = prefix / 'share' / PACKAGE
    assert (share / 'package.xml').read_bytes() == (ROOT / 'package.xml').read_bytes()
    for folder, pattern in (('config', '*.yaml'), ('urdf', '*.urdf')):
        shipped = sorted(p.name for p in (ROOT / folder).glob(pattern))
        installed = sorted(p.name for p in (share / folder).glob(pattern))
        assert shipped and installed == shipped, (folder, installed, shipped)
    marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE
    assert marker.is_file(), 'no ament index marker: get_package_prefix cannot find it'


@pytest.mark.parametrize('executable', EXECUTABLES)
def test_installed_executable_starts_and_stops_cleanly(executable, installed_environment, prefix,
                                                       ros_context, executor):
    import rclpy

    # ros2 run's look-up: <prefix from the ament index>/lib/<package>/<executable>.
    found = Path(look_up(installed_environment, cwd=prefix)['prefix'])
    path = found / 'lib' / PACKAGE / executable
    probe = rclpy.create_node('install_probe', context=ros_context)
    executor.add_node(probe)
    with NodeProcess([path], ros_context.get_domain_id(), env=installed_environment,
                     cwd=prefix) as proc:
        line = proc.wait_for_line(READY_LINES[executable])
        assert 'arm7' in line, line   # the default robot, found under share/
        spin_until(executor, lambda: executable in probe.get_node_names(), timeout_s=15.0)
        # The running executable found its default URDF in the install's share directory.
        urdf = get_parameter(probe, executor, executable, 'urdf_path').string_value
        assert Path(urdf) == prefix / 'share' / PACKAGE / 'urdf' / 'arm7.urdf', urdf
        assert_clean_exit(proc, proc.stop(signal.SIGINT))
