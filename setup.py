"""ament_python package; also installs with plain pip into a venv."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'fourwd_sim'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    # the interface definitions: the bag tools register them, tools/build_interfaces.py
    # builds them where no ROS distro provides them
    package_data={PACKAGE: ['interfaces/*/msg/*.msg']},
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', sorted(glob('config/*.yaml'))),
        (f'share/{PACKAGE}/launch', sorted(glob('launch/*.launch.py'))),
        (f'share/{PACKAGE}/rviz', sorted(glob('rviz/*.rviz'))),
    ],
    python_requires='>=3.10',
    # ROS packages (rclpy, message packages) are deliberately not listed: on a
    # ROS install they come from apt, in a plain venv from requirements-ros.txt.
    # numba, rosbags and mcap up to the next minor version after the one tested: the
    # package reaches into numba's cache/pycc and rosbags' storage (test_bag_files.py)
    install_requires=['numpy>=1.24', 'scipy>=1.10', 'PyYAML>=6', 'numba>=0.58,<0.69',
                      'matplotlib>=3.6', 'rosbags>=0.10,<0.12', 'mcap>=1.2,<1.7'],
    # study: fourwd-sim study (parameter studies on Dask, Sobol indices, Parquet results).
    # Upper bounds on what the study reaches into (distributed's scheduler API, SALib's
    # samplers, pyarrow's Parquet writer): the calendar year or minor after the one tested.
    # The exact set that last passed is constraints.txt; `make test-oldest` tries the
    # lower bounds.
    extras_require={'test': ['pytest>=7', 'mypy>=1.5', 'flake8>=6,<8'],
                    'study': ['dask[distributed]>=2024.1,<2027', 'distributed>=2024.1,<2027',
                              'SALib>=1.4,<1.7', 'pyarrow>=14,<28']},
    zip_safe=True,
    maintainer='fourwd_sim developers',
    maintainer_email='fourwd-sim@example.com',
    description='Real-time 1:10 4WD model car simulator for ROS 2 Jazzy',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'fourwd-sim = fourwd_sim.cli:main',
            'simulator = fourwd_sim.entry:simulator',
            'reference_model = fourwd_sim.entry:reference_model',
            'controller = fourwd_sim.entry:controller',
            'recorder = fourwd_sim.entry:recorder',
            'driver = fourwd_sim.entry:driver',
            'path_driver = fourwd_sim.entry:path_driver',
            'state_publisher = fourwd_sim.entry:state_publisher',
            'teleop = fourwd_sim.entry:teleop',
            'closed_loop = fourwd_sim.entry:closed_loop',
        ],
    },
)
