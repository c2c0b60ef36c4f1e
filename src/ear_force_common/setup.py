from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

package_name = 'ear_force_common'
CONFIG = Path('..', '..', 'config')
"""The workspace's config/ (one copy for every package): installed as share/ear_force_common/config, where
ear_force_common.params.find_config finds it through the ament index after a plain `colcon build`."""

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        *((str(Path('share', package_name, 'config', d.relative_to(CONFIG))),
           sorted(glob(str(d / '*.yaml')) + glob(str(d / '*.json')) + glob(str(d / '*.xml'))))   # the Foxglove
          # layout (json) and the Fast DDS profile (xml)
          for d in sorted({CONFIG, *(p for p in CONFIG.rglob('*') if p.is_dir())})),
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
