"""The layout shows the architecture (issue 11): pure cores, thin nodes, fakes apart, no node imports another's.

Read from the source (every module of every package under ``src/``, imports inside functions included) and,
for what a module pulls in through others, from a fresh interpreter that imports the pure side and looks at
``sys.modules``:

* no production package imports a fake: the fakes live in ``ear_force_fakes`` and nothing else imports it (the
  daq backends take ``ear_force_fakes.fake_nidaqmx`` only by name, from a parameter, through importlib);
* rclpy (directly or through ``ear_force_ros``) only in the ROS side: the nodes (``node.py``), the plumbing
  package, the launcher package, and the named ROS tools below; the pure side (``ear_force_common``,
  ``force_analysis``, the cores) imports no rclpy, not even through another module;
* no module imports another package's node module.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / 'src'
PACKAGES = sorted(p.parent.name for p in SRC.glob('*/package.xml'))

ROS_SIDE_PACKAGES = frozenset({'ear_force_ros', 'ear_force_bringup'})
"""Packages that are ROS plumbing or orchestration through and through (they start and observe graphs)."""

ROS_SIDE_MODULES = frozenset({
    'ear_force_safety.operator',       # the operator's console: service and parameter clients
    'ear_force_recorder.loadgen',      # publishes synthetic streams for the recorder benchmark
    'ear_force_recorder.player',       # republishes a bag
})
"""Modules besides the nodes (``<pkg>.node``) and :data:`ROS_SIDE_PACKAGES` that may import rclpy."""

PURE = ('ear_force_common', 'force_analysis', 'force_controller.laws', 'force_controller.inputs',
        'membrane_sim.plant', 'trajectory_server.profiles', 'ear_force_safety.core', 'ear_force_safety.guard',
        'ear_force_safety.command_gate', 'usm_driver.driver', 'force_sensor.pipeline')
"""The pure side: packages (every module) and core modules that must not pull in rclpy, even transitively."""


def modules() -> dict[str, Path]:
    """Every module of every package: dotted name -> file."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((SRC / pkg / pkg).rglob('*.py')):
            rel = path.relative_to(SRC / pkg).with_suffix('')
            parts = rel.parts[:-1] if rel.name == '__init__' else rel.parts
            out['.'.join(parts)] = path
    return out


def imported(name: str, path: Path) -> set[str]:
    """The absolute module names ``path`` (module ``name``) imports anywhere, relative imports resolved."""
    out: set[str] = set()
    package = name if path.name == '__init__.py' else name.rpartition('.')[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                anchor = package.split('.')
                anchor = anchor[:len(anchor) - (node.level - 1)]
                base = '.'.join([*anchor, base] if base else anchor)
            out.add(base)
            out.update(f'{base}.{a.name}' for a in node.names)     # `from pkg import node` names a module
    return out


MODULES = modules()


def test_the_fakes_are_a_package_of_their_own_and_nothing_else_imports_it() -> None:
    assert 'ear_force_fakes' in PACKAGES
    strays = [n for n in MODULES if n.rpartition('.')[2].startswith('fake') and not n.startswith('ear_force_fakes')]
    assert not strays, f'fakes outside ear_force_fakes: {strays}'
    users = {n: sorted(m for m in imported(n, p) if m.split('.')[0] == 'ear_force_fakes')
             for n, p in MODULES.items() if not n.startswith('ear_force_fakes')}
    assert not {n: m for n, m in users.items() if m}, 'a production module imports a fake'


def _ros_side(name: str) -> bool:
    return (name.split('.')[0] in ROS_SIDE_PACKAGES or name.rpartition('.')[2] == 'node'
            or name in ROS_SIDE_MODULES)


def test_rclpy_only_on_the_ros_side() -> None:
    wrong = {}
    for name, path in MODULES.items():
        ros = sorted(m for m in imported(name, path) if m.split('.')[0] in ('rclpy', 'ear_force_ros'))
        if ros and not _ros_side(name):
            wrong[name] = ros
    assert not wrong, f'rclpy outside the nodes and the ROS-side modules: {wrong}'
    for name in ROS_SIDE_MODULES:                     # the exceptions are real modules that do import it
        assert name in MODULES and any(m.split('.')[0] in ('rclpy', 'ear_force_ros')
                                       for m in imported(name, MODULES[name])), name


def test_no_module_imports_another_packages_node_module() -> None:
    wrong = {}
    for name, path in MODULES.items():
        own = name.split('.')[0]
        bad = sorted(m for m in imported(name, path)
                     if m in MODULES and m.rpartition('.')[2] == 'node' and m.split('.')[0] != own)
        if bad:
            wrong[name] = bad
    assert not wrong, wrong


def test_ear_force_common_holds_no_ros_plumbing() -> None:
    assert not [n for n in MODULES if n.startswith('ear_force_common.') and n.rpartition('.')[2] in ('ros', 'wiring')]
    assert 'ear_force_ros.wiring' in MODULES


@pytest.mark.parametrize('top', PURE)
def test_the_pure_side_pulls_in_no_rclpy(top: str) -> None:
    """Each pure package (all its modules) or core module, imported alone in a fresh interpreter: no rclpy, no
    message package and no ear_force_ros in ``sys.modules`` afterwards."""
    names = [n for n in MODULES if n == top or n.startswith(top + '.')] if '.' not in top else [top]
    assert names and all(n in MODULES for n in names), top
    code = ('import importlib, json, sys\n'
            f'for n in {names!r}:\n'
            '    if not n.endswith("__main__"):\n'
            '        importlib.import_module(n)\n'
            'print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in '
            '("rclpy", "ear_force_ros", "rosgraph_msgs", "sensor_msgs", "geometry_msgs", "std_msgs"))))\n')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == [], f'{top} pulls in ROS'


def test_the_launcher_reaches_the_analysis_only_through_its_summary() -> None:
    """launch (start), monitor and the session's machinery load no force_analysis module; only the summary step
    (ear_force_bringup.summary, which reads the run's trace.npz) does."""
    code = ('import json, sys\n'
            'import ear_force_bringup.launch, ear_force_bringup.monitor, ear_force_bringup.session\n'
            'print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] == "force_analysis")))\n'
            'import ear_force_bringup.summary\n'
            'print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] == "force_analysis")))\n')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    before, after = (json.loads(line) for line in proc.stdout.strip().splitlines()[-2:])
    assert before == [] and after, (before, after)
