from glob import glob

from setuptools import find_packages, setup

package_name = 'vibsep_ros'

# One executable per line, "name = module:function"; other nodes append here.
console_scripts = [
    'simulator = vibsep_ros.simulator:main',
    'motor = vibsep_ros.motor:main',
    'supervisor = vibsep_ros.supervisor:main',
    'vibsep-ros = vibsep_ros.cli:main',
    'logger = vibsep_ros.logger:main',
    'replay = vibsep_ros.replay:main',
    'visualizer = vibsep_ros.visualizer:main',
    'monitor = vibsep_ros.monitor:main',
    'diagnosis = vibsep_ros.diagnosis:main',
    'host = vibsep_ros.host:main',
]

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='vibsep developers',
    maintainer_email='vibsep@example.com',
    description='Live digital twin of a vibrating separator: simulator and motor nodes',
    license='Apache-2.0',
    entry_points={'console_scripts': console_scripts},
)
