"""config/fastdds/discovery.xml: every process of the graph points Fast DDS at it unless a profile file is set, and
Fast DDS parses it (a file it cannot read is an XMLPARSER line, and the defaults). What it changes, the start-up
time, is measured, not tested: docs/benchmarks.md."""

from __future__ import annotations

import subprocess
import sys

import pytest
from graph_util import ROOT, ros_env

PROFILE = ROOT / 'config' / 'fastdds' / 'discovery.xml'
VARS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE', 'RMW_IMPLEMENTATION')


@pytest.fixture
def clean_env(monkeypatch: pytest.MonkeyPatch) -> pytest.MonkeyPatch:
    for v in VARS:
        monkeypatch.delenv(v, raising=False)
    return monkeypatch


def test_the_profile_is_set_only_where_nothing_else_is(clean_env: pytest.MonkeyPatch) -> None:
    import os

    from ear_force_ros.wiring import use_discovery_profile

    assert use_discovery_profile() == str(PROFILE) and os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(PROFILE)
    clean_env.setenv('FASTRTPS_DEFAULT_PROFILES_FILE', '/lab/own.xml')          # a lab's own profile wins
    assert use_discovery_profile() is None and os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] == '/lab/own.xml'
    clean_env.delenv('FASTRTPS_DEFAULT_PROFILES_FILE')
    clean_env.setenv('FASTDDS_DEFAULT_PROFILES_FILE', '/lab/own3.xml')          # Fast DDS 3's name, too
    assert use_discovery_profile() is None and 'FASTRTPS_DEFAULT_PROFILES_FILE' not in os.environ
    clean_env.delenv('FASTDDS_DEFAULT_PROFILES_FILE')
    clean_env.setenv('RMW_IMPLEMENTATION', 'rmw_cyclonedds_cpp')                # not Fast DDS: nothing to set
    assert use_discovery_profile() is None and 'FASTRTPS_DEFAULT_PROFILES_FILE' not in os.environ


def test_a_missing_profile_is_one_warning(clean_env: pytest.MonkeyPatch, capsys) -> None:
    import os

    from ear_force_common.params import ParamError
    from ear_force_ros import wiring

    def nowhere(name: str) -> None:
        raise ParamError(f'config/{name} not found (looked in ...)')

    clean_env.setattr(wiring, 'find_config', nowhere)
    assert wiring.use_discovery_profile() is None and 'FASTRTPS_DEFAULT_PROFILES_FILE' not in os.environ
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith('warning: Fast DDS keeps its default discovery') and \
        'config/fastdds/discovery.xml not found' in err


PROBE = """
import rclpy
from ear_force_ros.wiring import use_discovery_profile
use_discovery_profile()
rclpy.init()
node = rclpy.create_node('profile_probe')
print('up', flush=True)
node.destroy_node()
rclpy.shutdown()
"""


@pytest.mark.ros
def test_fast_dds_reads_the_profile_without_an_error() -> None:
    """A malformed file would only print an XMLPARSER error and leave the defaults (a start-up 2-3 s slower): the
    probe's participant must come up with no such line. With a broken copy the same probe shows the error."""
    env = {k: v for k, v in ros_env().items() if k not in VARS[:2]}
    ok = subprocess.run([sys.executable, '-c', PROBE], env=env, capture_output=True, text=True, timeout=60)
    out = ok.stdout + ok.stderr                                   # Fast DDS logs its errors on stdout
    assert ok.returncode == 0 and 'up' in ok.stdout, out
    assert 'XMLPARSER' not in out and 'Error' not in out, out
    broken = subprocess.run([sys.executable, '-c', PROBE], capture_output=True, text=True, timeout=60,
                            env=dict(env, FASTRTPS_DEFAULT_PROFILES_FILE=str(ROOT / 'README.md')))
    assert broken.returncode == 0 and 'XMLPARSER' in broken.stdout + broken.stderr, broken.stdout + broken.stderr
