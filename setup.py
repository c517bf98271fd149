"""ament_python packaging of fjr (``colcon build`` and ``pip install -e .`` both use this)."""

from glob import glob

from setuptools import setup

PACKAGE = 'fjr'

# Every console script is both a `ros2 run fjr <exe>` executable and a venv command.
EXECUTABLES = {
    'fjr': 'fjr_bringup.cli:main',
    'plant': 'fjr_plant.node:main',
    'voltage_controller': 'fjr_controller.node:main',
    'trajectory': 'fjr_controller.trajectory_node:main',
    'recorder': 'fjr_record.recorder:main',
    'bringup': 'fjr_bringup.cli:run_main',
    'controller_manager': 'fjr_manager.node:main',
}

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=[
        'fjr',
        'fjr_jit',
        'fjr_params',
        'fjr_msgs_py',
        'fjr_ros',
        'fjr_robot',
        'fjr_plant',
        'fjr_controller',
        'fjr_hardware',
        'fjr_manager',
        'fjr_bag',
        'fjr_record',
        'fjr_rt',
        'fjr_sim',
        'fjr_study',
        'fjr_report',
        'fjr_bringup',
    ],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + PACKAGE + '/config/scenarios', sorted(glob('config/scenarios/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='fjr developers',
    maintainer_email='fjr@example.com',
    description='Robust voltage control of an electrically driven flexible-joint robot arm.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()]
    },
)
