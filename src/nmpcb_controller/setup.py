from setuptools import find_packages, setup

package_name = 'nmpcb_controller'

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
    description='MDD-I / MDD-II / MPC-DCBF model predictive controllers on CasADi',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'mpc_controller = nmpcb_controller.controller_node:main',
            'ackermann_adapter = nmpcb_controller.ackermann_adapter_node:main',
        ],
    },
)
