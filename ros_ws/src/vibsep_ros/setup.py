from glob import glob

from setuptools import find_packages, setup

package_name = 'vibsep_ros'

# One executable per line, "name = module:function"; other nodes append here.
console_scripts = [
    'simulator = vibsep_ros.nodes.simulator:main',
    'motor = vibsep_ros.nodes.motor:main',
    'supervisor = vibsep_ros.supervisor.main:main',
    'vibsep-ros = vibsep_ros.cli.ros:main',
    'logger = vibsep_ros.nodes.logger:main',
    'replay = vibsep_ros.nodes.replay:main',
    'visualizer = vibsep_ros.nodes.visualizer:main',
    'monitor = vibsep_ros.nodes.monitor:main',
    'diagnosis = vibsep_ros.nodes.diagnosis:main',
    'host = vibsep_ros.supervisor.host:main',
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
    description=('Live digital twin of a vibrating separator: simulator, drive, MCAP logger, Rerun '
                 'visualizer, monitor, diagnosis, replay and supervisor as ROS 2 nodes over vibsep_core'),
    license='Apache-2.0',
    entry_points={'console_scripts': console_scripts},
)
