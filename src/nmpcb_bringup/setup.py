from glob import glob

from setuptools import find_packages, setup

package_name = 'nmpcb_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # config/ links to the workspace's top-level config/ folder.
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/config/profiles', glob('config/profiles/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='nmpcb developers',
    maintainer_email='nmpcb@example.com',
    description='The nmpcb command, the launcher and graph table, launch files and configs',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'nmpcb = nmpcb_bringup.cli:main',
            'live_view = nmpcb_bringup.live_view_node:main',
        ],
    },
)
