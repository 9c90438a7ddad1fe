"""ament_python package definition for hydro_ftc (also pip-installable for the project venv)."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'hydro_ftc'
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
        'console_scripts': [
            'hydro-ftc = hydro_ftc.app.cli:main',
            'plant = hydro_ftc.ros.plant_node:main',
            'controller = hydro_ftc.ros.controller_node:main',
            'detector = hydro_ftc.ros.detector_node:main',
            'recorder = hydro_ftc.ros.recorder_node:main',
            'monitor = hydro_ftc.ros.monitor_node:main',
        ],
    },
)
