import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'ecat_arm'


def tree(src: str, dst: str) -> list[tuple[str, list[str]]]:
    """data_files entries that install every file under src (symlinks followed) below dst."""
    entries = []
    for root, _dirs, files in os.walk(src, followlinks=True):
        if files:
            rel = os.path.relpath(root, src)
            entries.append((os.path.normpath(os.path.join(dst, rel)),
                            [os.path.join(root, f) for f in sorted(files)]))
    return entries


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        *tree('config', 'share/' + package_name + '/config'),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='ecat_arm maintainers',
    maintainer_email='maintainers@ecat-arm.invalid',
    description='ROS 2 nodes, launcher and CLI of ecat_arm.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'ecat-arm = ecat_arm.cli:main',
            'hardware = ecat_arm.nodes.hardware:main',
            'torque_servo = ecat_arm.nodes.torque_servo:main',
            'impedance = ecat_arm.nodes.impedance:main',
            'reference = ecat_arm.nodes.reference:main',
            'recorder = ecat_arm.nodes.recorder:main',
            'foxglove = ecat_arm.nodes.foxglove:main',
        ],
    },
)
