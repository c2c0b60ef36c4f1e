from setuptools import find_packages, setup

package_name = 'ear_force_common'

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
        "Shared pure-Python pieces of the ear-surgery force-control graph: SI/paper unit "
        "conversion, scalar-or-batch array operations, ROS 2 parameter-file loading."
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
        ],
    },
)
