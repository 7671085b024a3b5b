from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'gw_dynamics'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + PACKAGE + '/config/scenarios', sorted(glob('config/scenarios/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='gw-pointing developers',
    maintainer_email='developers@gw-pointing.example.com',
    description='Spacecraft plant, orbits, sensors, link delay and the simulation runtime.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'gw_plant = gw_dynamics.ros.plant_node:main',
            'gw_sensors = gw_dynamics.ros.sensors_node:main',
            'gw_link_delay = gw_dynamics.ros.link_node:main',
            'gw_recorder = gw_dynamics.bag.transport.recorder_node:main',
            'gw_composed = gw_dynamics.runner.composed:main',
            'gw_run = gw_dynamics.runner.run_cli:main',
            'gw_player = gw_dynamics.bag.transport.player_node:main',
            'gw_replay = gw_dynamics.runner.replay_cli:main',
            'gw_bag_recover = gw_dynamics.runner.recover_cli:main',
        ],
        # how the runner finds the packages of a run (gw_dynamics.framework.registry)
        'gw_pointing.packages': ['gw_dynamics = gw_dynamics.plugin:PACKAGE'],
    },
)
