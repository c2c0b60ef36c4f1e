"""Shared fixtures: the default plant parameters and the paper's profiles."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest
from attack_table import collect_worker_table, print_tables

from membrane_sim.plant import PlantParams
from trajectory_server.profiles import RaisedCosineSine, SCurve

# The test process's own participants (the attackers, the probes) use the graph's Fast DDS profile, as every node
# and the launcher do (ear_force_ros.wiring.use_discovery_profile); the graphs it starts inherit it.
if not any(os.environ.get(v) for v in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')):
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(Path(__file__).resolve().parents[1] / 'config' / 'fastdds'
                                                       / 'discovery.xml')


@pytest.fixture(scope='session')
def plant_params() -> PlantParams:
    """The calibrated default plant of config/membrane_sim.yaml."""
    return PlantParams.from_file()


@pytest.fixture(scope='session')
def ideal_params(plant_params: PlantParams) -> PlantParams:
    """The nominal model (48) exactly: no friction, disturbance, delay, contact or sensor errors."""
    return plant_params.replace(
        stage_damping=248.4, stage_stiffness=202.0, stage_gain=4940.0, stage_mass=1.0,
        friction_coulomb_v=0.0, friction_static_v=0.0, disturbance_amplitude_v=0.0,
        actuator_delay_samples=0, membrane_contact_position_mm=1e6, membrane_contact_spread_mm=0.0,
        sensor_noise_rms_n=0.0, sensor_offset_spread_n=0.0, encoder_resolution_mm=0.0)


@pytest.fixture(scope='session')
def scurve() -> SCurve:
    """The paper's S-curve, (51)-(52): a = 0.6 s, b = 1.6 s, A = 0.2 N, 3 s long."""
    return SCurve(amplitude_n=0.2, start_s=0.6, end_s=1.6, duration_s=3.0)


@pytest.fixture(scope='session')
def sine_1hz() -> RaisedCosineSine:
    """Eq. (53) at 1 Hz, 3 s."""
    return RaisedCosineSine(amplitude_n=0.2, frequency_hz=1.0, duration_s=3.0)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """A test is timed on the wall clock (`serial`: scripts/test.sh runs it alone) or safe beside another worker
    (`parallel_safe`), never both: the two markers choose the phase it runs in."""
    both = [i.nodeid for i in items if i.get_closest_marker('serial') and i.get_closest_marker('parallel_safe')]
    if both:
        raise pytest.UsageError(f'marked both serial and parallel_safe: {", ".join(both)}')


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node: Any, error: Any) -> None:
    """pytest-xdist, on the controller: a worker ended; keep the attack table it ran (tests/attack_table.py)."""
    output = getattr(node, 'workeroutput', None)
    if output:
        collect_worker_table(node.config, output)


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: pytest.Config) -> None:
    """The attack suite's table of cases, from this process and from every xdist worker."""
    print_tables(config, terminalreporter.write_line)
