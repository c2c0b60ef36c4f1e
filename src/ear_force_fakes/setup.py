from setuptools import find_packages, setup

package_name = 'ear_force_fakes'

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
    description='Fakes of the hardware for CI and a bench without it: the C-867, the FS1500NS, the NI rig.',
    license='Apache-2.0',
)
