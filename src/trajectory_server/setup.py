from setuptools import find_packages, setup

package_name = 'trajectory_server'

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
        "Desired contact-force profiles (S-curve eqs. 51-52, raised-cosine sine eq. 53, step, ramp, "
        "hold, CSV, sequence) as a pure core, and the trajectory_server node."
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'trajectory_server = trajectory_server.node:main',
        ],
    },
)
