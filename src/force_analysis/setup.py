from setuptools import find_packages, setup

package_name = 'force_analysis'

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
        "Offline tools: closed-loop runner, batch sweeps, the paper's error metrics and "
        "significance tests, the Table II reproduction and its plots."
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'reproduce_paper = force_analysis.reproduce:main',
        ],
    },
)
