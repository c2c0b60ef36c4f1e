from setuptools import find_packages, setup

package_name = 'membrane_sim'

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
        "Simulated PILine stage, Hunt-Crossley membrane and FS1500NS force sensor (paper eq. 2) as "
        "a pure core, and the membrane_sim node standing in for usm_driver and force_sensor."
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'membrane_sim = membrane_sim.node:main',
        ],
    },
)
