from setuptools import find_packages, setup

package_name = 'ecat_arm_core'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='ecat_arm maintainers',
    maintainer_email='maintainers@ecat-arm.invalid',
    description='Pure-Python core of ecat_arm (plant, drives, controllers, metrics).',
    license='Apache-2.0',
)
