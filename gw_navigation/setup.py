from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'gw_navigation'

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
    description='Navigation and guidance: MEKF, baselines, pointing error, PAA, acquisition.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'gw_navigation = gw_navigation.navigation_node:main',
        ],
        'gw_pointing.packages': ['gw_navigation = gw_navigation.plugin:PACKAGE'],
    },
)
