"""The colcon workspace: package metadata in src/ and what scripts/setup.sh built from it."""

from __future__ import annotations

import configparser
import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / 'install'
PACKAGES = sorted(p.parent.name for p in ROOT.glob('src/*/package.xml'))
EMAIL = re.compile(r'^[^@\s]+@[^@\s]+\.[^@\s]+$')


def require_install() -> None:
    if not INSTALL.is_dir():
        pytest.fail(f'{INSTALL} is missing: run scripts/setup.sh first', pytrace=False)


def test_packages_found():
    assert PACKAGES, 'no src/*/package.xml found'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_xml(pkg):
    path = ROOT / 'src' / pkg / 'package.xml'
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        pytest.fail(f'{path} does not parse: {exc}', pytrace=False)
    assert root.tag == 'package'
    assert root.get('format') == '3', f'{path}: want <package format="3">'
    assert root.findtext('name') == pkg, f'{path}: <name> is not the folder name {pkg!r}'
    emails = [m.get('email', '') for m in root.findall('maintainer')]
    assert emails and all(EMAIL.match(e) for e in emails), f'{path}: every <maintainer> needs an email'
    assert root.findtext('export/build_type') == 'ament_python', f'{path}: build_type is not ament_python'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_setup_cfg_scripts_in_lib(pkg):
    cfg = configparser.ConfigParser(interpolation=None)
    assert cfg.read(ROOT / 'src' / pkg / 'setup.cfg'), f'src/{pkg}/setup.cfg is missing'
    want = f'$base/lib/{pkg}'
    assert cfg.get('develop', 'script_dir', fallback=None) == want
    assert cfg.get('install', 'install_scripts', fallback=None) == want


@pytest.mark.parametrize('pkg', PACKAGES)
def test_resource_marker(pkg):
    assert (ROOT / 'src' / pkg / 'resource' / pkg).is_file()


@pytest.mark.parametrize('pkg', PACKAGES)
def test_built_as_ament_python(pkg):
    require_install()
    hook = INSTALL / pkg / 'share' / pkg / 'hook' / 'ament_prefix_path.sh'
    assert hook.is_file(), f'{hook} is missing: colcon did not build {pkg} as ament_python'


def test_ament_index_lists_every_package():
    require_install()
    if not os.environ.get('AMENT_PREFIX_PATH'):
        pytest.fail('AMENT_PREFIX_PATH is not set: source scripts/env.sh', pytrace=False)
    from ament_index_python.packages import get_packages_with_prefixes

    index = get_packages_with_prefixes()
    assert 'rclpy' in index, 'the venv (ROS wheels) is not on AMENT_PREFIX_PATH'
    for pkg in PACKAGES:
        assert pkg in index, f'{pkg} is not in the ament index'
        assert Path(index[pkg]).resolve() == (INSTALL / pkg).resolve(), f'{pkg} is found in {index[pkg]}'


def _console_scripts(pkg: str) -> list[str]:
    """The executables setup.py declares (name = module:function)."""
    import re

    text = (ROOT / 'src' / pkg / 'setup.py').read_text()
    return re.findall(r"'([A-Za-z_][\w-]*) = [\w.]+:\w+'", text)


EXECUTABLES = [(pkg, exe) for pkg in PACKAGES for exe in _console_scripts(pkg)]


def test_the_graph_has_its_executables():
    names = set(EXECUTABLES)
    for pair in [('membrane_sim', 'membrane_sim'), ('force_controller', 'force_controller'),
                 ('trajectory_server', 'trajectory_server'), ('ear_force_bringup', 'launch_graph')]:
        assert pair in names, pair


@pytest.mark.parametrize('pkg, exe', EXECUTABLES)
def test_ros2_run_finds_every_executable(pkg, exe):
    """What `ros2 run <pkg> <exe>` does: the package prefix from the ament index, then lib/<pkg>/<exe>."""
    require_install()
    from ament_index_python.packages import get_package_prefix

    path = Path(get_package_prefix(pkg)) / 'lib' / pkg / exe
    assert path.is_file() and os.access(path, os.X_OK), f'{path} is missing or not executable'
