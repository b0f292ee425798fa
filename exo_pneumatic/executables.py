"""
The package's executables: one table for setup.py, the dispatcher and the tests.

Each name is what ``ros2 run exo_pneumatic <name>`` starts after ``colcon build``; in a pip
venv the same names are reached through the single prefixed entry ``exo-pneumatic <name>``.
This module imports nothing, so that setup.py can read it before the package is installed.
"""

EXECUTABLES = {
    'paper': 'exo_pneumatic.paper.cli:main',
    'joint_drive': 'exo_pneumatic.ros.drive_node:main',
    'sim_plant': 'exo_pneumatic.ros.plant_node:main',
    'mode_manager': 'exo_pneumatic.ros.mode_manager_node:main',
    'trajectory_follower': 'exo_pneumatic.ros.trajectory_node:main',
    'bringup': 'exo_pneumatic.ros.bringup:main',
    'session': 'exo_pneumatic.session.cli:main',
    'record': 'exo_pneumatic.bag.record_node:main',
    'bag': 'exo_pneumatic.bag.cli:main',
    'calibrate': 'exo_pneumatic.calibration.cli:main',
    'driver_template': 'exo_pneumatic.ros.driver_template:main',
    'check_driver': 'exo_pneumatic.ros.check_driver:main',
}

PREFIXED_ENTRY = 'exo-pneumatic'
