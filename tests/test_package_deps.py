"""Every package.xml declares what its package imports (issue 11: rosdep must install what the code needs).

rosdep itself needs the rosdistro index, which these machines cannot reach; so this test reads every
module of every package (``src/<pkg>/<pkg>/**.py``, lazy imports inside functions included), maps each
import that is not the standard library's to what ``package.xml`` must name, and fails on a missing one:

* a package of this workspace or a ROS package: an ``<exec_depend>`` (or ``<depend>``) on it;
* a Python library with a rosdep key: the key (:data:`ROSDEP_KEYS`, looked up in ros/rosdistro's
  ``rosdep/python.yaml`` on 2026-12-15);
* a library without one (:data:`PIP_ONLY`): a comment in package.xml with the pip line that installs it,
  at the version requirements.txt pins.

An import that is in none of these tables fails too: add it to the right one.
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest
from catkin_pkg.package import parse_package

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = sorted(p.parent.name for p in (ROOT / 'src').glob('*/package.xml'))

ROS_PACKAGES = frozenset({
    'rclpy', 'ament_index_python', 'rcl_interfaces', 'builtin_interfaces', 'std_msgs', 'std_srvs',
    'sensor_msgs', 'geometry_msgs', 'diagnostic_msgs', 'rosgraph_msgs'})
"""ROS packages the code imports (their rosdep key is their name)."""

ROSDEP_KEYS = {
    'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'matplotlib': 'python3-matplotlib', 'yaml': 'python3-yaml',
    'serial': 'python3-serial', 'tqdm': 'python3-tqdm', 'markdown': 'python3-markdown',
    'rosbags': 'python3-rosbags-pip', 'pipython': 'python3-pipython-pip'}
"""Python import -> its rosdep key (rosdistro ``rosdep/python.yaml``; the ``-pip`` keys install from PyPI)."""

PIP_ONLY = {'mcap': 'mcap', 'lz4': 'mcap', 'zstandard': 'mcap', 'nidaqmx': 'nidaqmx', 'foxglove': 'foxglove-sdk',
            'websockets': 'websockets', 'dask': 'distributed', 'pyarrow': 'pyarrow',
            'optuna': 'optuna'}
"""Python import -> the PyPI requirement that brings it, for libraries rosdistro has no key for (mcap brings lz4
and zstandard, which the fast bag reader imports for the chunks it decompresses itself)."""


def imports(pkg: str) -> dict[str, str]:
    """Every top-level module ``pkg``'s code imports outside the standard library -> one file that does."""
    out: dict[str, str] = {}
    for path in sorted((ROOT / 'src' / pkg / pkg).rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for name in names:
                top = name.split('.')[0]
                if top not in sys.stdlib_module_names and top not in (pkg, '__future__'):
                    out.setdefault(top, str(path.relative_to(ROOT)))
    return out


def pins() -> dict[str, str]:
    """requirements.txt's ``name==version`` pins, by lower-case name."""
    out = {}
    for line in (ROOT / 'requirements.txt').read_text().splitlines():
        m = re.match(r'^([A-Za-z0-9_.-]+)==(\S+)', line.strip())
        if m:
            out[m.group(1).lower()] = m.group(2)
    return out


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_xml_declares_every_import(pkg: str) -> None:
    xml = ROOT / 'src' / pkg / 'package.xml'
    declared = {d.name for d in parse_package(str(xml)).exec_depends}
    text = xml.read_text()
    missing, unknown = [], []
    for top, where in sorted(imports(pkg).items()):
        if top in PACKAGES or top in ROS_PACKAGES:
            key = top
        elif top in ROSDEP_KEYS:
            key = ROSDEP_KEYS[top]
        elif top in PIP_ONLY:
            req = PIP_ONLY[top]
            pin = pins().get(req)
            line = f'pip install {req}=={pin}'
            if pin is None:
                missing.append(f'{top} ({where}): {req} is not pinned in requirements.txt')
            elif not re.search(rf'pip install\b[^\n]*\b{re.escape(req)}=={re.escape(pin)}(\s|$)', text, re.I):
                missing.append(f'{top} ({where}): no rosdep key; package.xml needs a comment with `{line}`')
            continue
        else:
            unknown.append(f'{top} ({where})')
            continue
        if key not in declared:
            missing.append(f'{top} ({where}): <exec_depend>{key}</exec_depend>')
    assert not unknown, f'{pkg}: imports in no table of this test (add them with their rosdep key): {unknown}'
    assert not missing, f'{pkg}/package.xml misses: ' + '; '.join(missing)


def test_the_tables_name_only_what_the_code_imports() -> None:
    """No stale entries: every library in the tables is imported by some package."""
    used = set().union(*(imports(p) for p in PACKAGES))
    stale = (ROS_PACKAGES | set(ROSDEP_KEYS) | set(PIP_ONLY)) - used
    assert not stale, f'not imported any more: {sorted(stale)}'
