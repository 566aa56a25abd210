from setuptools import find_packages, setup

package_name = 'nmpcb_bag'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='nmpcb developers',
    maintainer_email='nmpcb@example.com',
    description='MCAP bags as rosbag2 writes them: the recorder node, replay and the offline check of a recorded run',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'mcap_recorder = nmpcb_bag.recorder_node:main',
            'mcap_replay = nmpcb_bag.replay:main',
        ],
    },
)
