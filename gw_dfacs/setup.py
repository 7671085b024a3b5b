from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'gw_dfacs'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='gw-pointing developers',
    maintainer_email='developers@gw-pointing.example.com',
    description='DFACS: H-infinity attitude/MOSA control, test-mass control, thruster allocation.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'gw_dfacs = gw_dfacs.dfacs_node:main',
        ],
        'gw_pointing.packages': ['gw_dfacs = gw_dfacs.plugin:PACKAGE'],
    },
)
