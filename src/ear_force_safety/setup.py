from setuptools import find_packages, setup

package_name = 'ear_force_safety'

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
        "Safety supervisor: force-limit trip with retract, watchdogs, NaN guards, limits and e-stop."
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'safety_supervisor = ear_force_safety.node:main',
            'operator = ear_force_safety.operator:main',
        ],
    },
)
