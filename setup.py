"""Packaging for trajectory_ik (ament_python)."""
from glob import glob

from setuptools import find_packages
from setuptools import setup

PACKAGE = 'trajectory_ik'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + PACKAGE + '/urdf', sorted(glob('urdf/*.urdf'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='trajectory_ik developers',
    maintainer_email='trajectory-ik@example.com',
    description='Cartesian trajectory tracking by damped differential IK, with a PyBullet arm.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'ik_controller = trajectory_ik.ros.ik_controller:main',
            'arm_sim = trajectory_ik.ros.arm_sim:main',
            'arm_view = trajectory_ik.ros.arm_view:main',
        ],
    },
)
