from glob import glob

from setuptools import setup

PACKAGE = 'gw_dynamics'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=[PACKAGE, PACKAGE + '.nodes', PACKAGE + '.launch'],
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
            'gw_plant = gw_dynamics.nodes.plant_node:main',
            'gw_sensors = gw_dynamics.nodes.sensors_node:main',
            'gw_link_delay = gw_dynamics.nodes.link_node:main',
            'gw_recorder = gw_dynamics.nodes.recorder_node:main',
            'gw_composed = gw_dynamics.nodes.composed:main',
            'gw_run = gw_dynamics.launch.run_cli:main',
            'gw_player = gw_dynamics.nodes.player_node:main',
            'gw_replay = gw_dynamics.launch.replay_cli:main',
            'gw_bag_recover = gw_dynamics.launch.recover_cli:main',
        ],
    },
)
