from setuptools import find_packages, setup

package_name = 'force_sensor'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Ear force-control maintainers',
    maintainer_email='maintainer@earforce.dev',
    description=(
        "Driver node for the Honeywell FS1500NS force sensor behind an ADC (publishes "
        "geometry_msgs/WrenchStamped)."
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'force_sensor = force_sensor.node:main',
        ],
    },
)
