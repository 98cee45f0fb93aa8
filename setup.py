"""Packaging for trajectory_ik (ament_python)."""
from glob import glob
import os
import subprocess
import sys

from setuptools import Extension
from setuptools import find_packages
from setuptools import setup
from setuptools.command.build_ext import build_ext

PACKAGE = 'trajectory_ik'
AOT_KERNELS = PACKAGE + '.core.kernels.aot'


class BuildKernels(build_ext):
    """Compile the kernels ahead of time (numba.pycc) where Numba is installed, else skip.

    The kernels then run through Numba's JIT or as plain Python: a build never fails for it.
    """

    def build_extension(self, ext):
        if ext.name != AOT_KERNELS:
            return super().build_extension(ext)
        here = os.path.dirname(os.path.abspath(__file__))
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [here] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
        output = os.path.dirname(os.path.abspath(self.get_ext_fullpath(ext.name)))
        status = subprocess.call([sys.executable, '-m', PACKAGE + '.core.kernels.aot_build',
                                  output], cwd=here, env=env)
        if status != 0:
            print('trajectory_ik: building without the ahead-of-time kernels', file=sys.stderr)


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + PACKAGE + '/urdf', sorted(glob('urdf/*.urdf') + glob('urdf/*.xacro'))),
    ],
    install_requires=['setuptools'],
    ext_modules=[Extension(AOT_KERNELS, sources=[])],
    cmdclass={'build_ext': BuildKernels},
    zip_safe=False,
    maintainer='trajectory_ik developers',
    maintainer_email='trajectory-ik@example.com',
    description='Cartesian trajectory tracking by damped differential IK, with a PyBullet arm.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'ik_controller = trajectory_ik.ros.ik_controller.node:main',
            'arm_sim = trajectory_ik.ros.arm_sim.node:main',
            'arm_view = trajectory_ik.ros.arm_view.node:main',
        ],
    },
)
