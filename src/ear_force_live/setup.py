from setuptools import find_packages, setup

package_name = 'ear_force_live'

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
    description='The live view: the force-control graph served to the Foxglove app (foxglove-sdk WebSocket server).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'live = ear_force_live.node:main',
        ],
    },
)
