from setuptools import find_packages, setup

package_name = 'ear_force_recorder'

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
        "Records every topic of the force-control graph, raw, to rosbag2 bags with MCAP storage."
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder = ear_force_recorder.node:main',
            'player = ear_force_recorder.player:main',
        ],
    },
)
