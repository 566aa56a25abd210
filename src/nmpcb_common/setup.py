from setuptools import find_packages, setup

package_name = 'nmpcb_common'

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
    description=('What every nmpcb package shares: geometry, the car, plans, scans, parameters, message conversion, '
                 'node helpers'),
    license='Apache-2.0',
)
