from setuptools import find_packages, setup

package_name = 'ear_force_bringup'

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
        "Starts the ear-surgery force-control graph from a YAML profile and runs an experiment."
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'launch_graph = ear_force_bringup.launch:main',
            'compose = ear_force_bringup.compose:main',
            'experiment = ear_force_bringup.experiment:main',
        ],
    },
)
