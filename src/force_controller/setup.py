from setuptools import find_packages, setup

package_name = 'force_controller'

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
        "Force-tracking control laws of Ding et al. (PI+DOB, MBITSMFC eq. 49, MFITSMFC eq. 50, "
        "AITSMFC eq. 47/34 with the robust exact differentiator eq. 45) as pure cores, and the "
        "force_controller node."
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'force_controller = force_controller.node:main',
        ],
    },
)
