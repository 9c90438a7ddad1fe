"""ament_python package definition for hydro_ftc (also pip-installable for the project venv)."""
import sys
from glob import glob

from setuptools import find_packages, setup

package_name = 'hydro_ftc'

NODE_SCRIPTS = [
    'plant = hydro_ftc.ros.plant_node:main',
    'controller = hydro_ftc.ros.controller_node:main',
    'detector = hydro_ftc.ros.detector_node:main',
    'recorder = hydro_ftc.ros.recorder_node:main',
    'graph = hydro_ftc.ros.host:main',
    'monitor = hydro_ftc.ros.monitor_node:main',
    'plot_bridge = hydro_ftc.ros.plot_bridge_node:main',
    'adapter = hydro_ftc.ros.adapter_node:main',
]
"""The executables of ``ros2 run hydro_ftc NAME``. A ROS build (colcon runs ``setup.py
install`` / ``develop``) installs them into ``lib/hydro_ftc`` (setup.cfg), where ``ros2 run``
and ``ros2 launch`` look. A pip install (a wheel or an editable wheel) gets only ``hydro-ftc``,
so that generic names such as ``plant`` never land on a virtualenv's PATH; there ``hydro-ftc
node NAME`` starts a node the same way."""
ROS_BUILD = bool({'install', 'develop'} & set(sys.argv[1:]))
share = 'share/' + package_name

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        (share, ['package.xml']),
        (share + '/config', glob('config/*.yaml')),
        (share + '/config/scenarios', glob('config/scenarios/*.yaml')),
        (share + '/config/scenarios/ideal', glob('config/scenarios/ideal/*.yaml')),
        (share + '/config/campaigns', glob('config/campaigns/*.yaml')),
        (share + '/config/mappings', glob('config/mappings/*.yaml')),
        (share + '/launch', glob('launch/*.launch.py')),
        (share + '/layouts', glob('docs/layouts/*')),
        (share + '/dds', ['hydro_ftc/dds/loopback.xml']),
    ],
    package_data={package_name: ['dds/*.xml']},
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='hydro_ftc developers',
    maintainer_email='dev@hydro-ftc.invalid',
    description=('Internal leakage fault detection and fault-tolerant control of hydraulic '
                 'actuators'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': ['hydro-ftc = hydro_ftc.app.cli:main']
        + (NODE_SCRIPTS if ROS_BUILD else []),
    },
)
