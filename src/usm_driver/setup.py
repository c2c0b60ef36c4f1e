from setuptools import find_packages, setup

package_name = 'usm_driver'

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
        "Driver node for the PI C-867 controller and PILine M-663 ultrasonic motor stage (publishes "
        "sensor_msgs/JointState, takes voltage commands)."
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'usm_driver = usm_driver.node:main',
        ],
    },
)
