"""Stage identification, eq. (2)/(48): the sim's stage and the paper's stage recovered from bags.

No ROS graph: the data are generated offline and written to bags the way the graph records
them (sensor_msgs/JointState, SI: V on the command, m on the encoder), then read back by the
CLI, ``python -m force_analysis.identify``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from graph_util import ROOT
from scipy import signal

from ear_force_common import interfaces as itf
from ear_force_common.params import load_ros_params
from ear_force_common.units import m_from_mm
from ear_force_recorder.bag import BagWriter
from force_analysis import identify
from force_analysis.identify import chirp_excitation, prbs_excitation
from force_controller.laws import LAWS, law_params_from_ros
from membrane_sim.plant import Plant, PlantParams

T0_NS = 1_700_000_000_000_000_000
"""The first sample's stamp (a wall-clock date, as on the rig)."""
TOL = 0.05
"""The issue's bound: each identified value within 5 % of the truth."""


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _joint_state(ts, stamp_ns: int, name: str, position: float, velocity: float | None = None) -> bytes:
    T = ts.types
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    msg = T['sensor_msgs/msg/JointState'](
        T['std_msgs/msg/Header'](T['builtin_interfaces/msg/Time'](sec, nsec), ''), [name], np.array([position]),
        np.zeros(0) if velocity is None else np.array([velocity]), np.zeros(0))
    return ts.serialize_cdr(msg, 'sensor_msgs/msg/JointState')


def write_graph_bag(path: Path, u_v: np.ndarray, x_m: np.ndarray, ts_s: float = 0.001,
                    streams: tuple[str, ...] = ('command', 'position')) -> Path:
    """A bag as the graph records it, with the project's BagWriter: encoder sample k and the command
    answering it share the stamp t_k (the command is published a little later)."""
    ts = _typestore()
    period = int(round(ts_s * 1e9))
    with BagWriter(path, run_metadata={'mode': 'lockstep', 'profile': {'profile': 'identification'}}) as w:
        if 'position' in streams:
            w.add_topic(itf.JOINT_STATES.recorded, itf.JOINT_STATES.type, itf.JOINT_STATES.qos)
        if 'command' in streams:
            w.add_topic(itf.COMMAND.recorded, itf.COMMAND.type, itf.COMMAND.qos)
        prev = x_m[0]
        for i, (u, x) in enumerate(zip(u_v, x_m, strict=True)):
            stamp = T0_NS + i * period
            if 'position' in streams:
                w.write(itf.JOINT_STATES.recorded, stamp,
                        _joint_state(ts, stamp, itf.STAGE_JOINT, float(x), float(x - prev) / ts_s))
            if 'command' in streams:
                w.write(itf.COMMAND.recorded, stamp + 200_000, _joint_state(ts, stamp, itf.COMMAND_CHANNEL, float(u)))
            prev = x
    return path


def drive_sim(params: PlantParams, u_v: np.ndarray, seed: int) -> np.ndarray:
    """Encoder positions [m] of membrane_sim's Plant driven open loop: measure sample k, then step(u_k)."""
    plant = Plant(params, seed=seed)
    x = np.empty(u_v.size)
    for i, u in enumerate(u_v):
        x[i], _ = plant.measure()
        plant.step(float(u))
    return x


def run_cli(*args: str | Path) -> int:
    return identify.main([str(a) for a in args])


def _read_result(path: Path) -> dict:
    return load_ros_params(path, 'stage_identification')


def _assert_within(found: dict, truth: dict) -> None:
    for name, true in truth.items():
        assert found[name] == pytest.approx(true, rel=TOL), f'{name}: {found[name]} vs {true}'


# -- (a) the sim's stage ---------------------------------------------------------------------------

SIM_SEED = 11


@pytest.fixture(scope='module')
def sim_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, PlantParams, np.ndarray]:
    """The default chirp on membrane_sim's Plant, tool off the membrane, recorded like the graph does.

    The contact is moved 10 mm ahead (the tool off the membrane; the default is 20 um), and the
    plant integrates at 100 inner steps per sample instead of 10: at 10 kHz its semi-implicit
    Euler step makes the stage behave as (b, k, T) / (1 - h b), 3.95 % above the file's values
    for b = 380, which this identification recovers (see docs/hardware.md) and which would leave
    the 5 % bound nearly no room for the friction and the disturbance. Everything else -- Coulomb
    and static friction, the slow disturbance, the 0.1 um encoder, the 1-sample delay -- is the
    file's.
    """
    params = PlantParams.from_file(overrides={'membrane.contact_position_mm': 10.0, 'timing.substeps': 100})
    exc = chirp_excitation()
    x_m = drive_sim(params, exc.u_v, SIM_SEED)
    bag = write_graph_bag(tmp_path_factory.mktemp('sim') / 'excitation', exc.u_v, x_m)
    return bag, params, x_m


def test_recovers_the_sims_stage(sim_run, tmp_path: Path, capsys) -> None:
    bag, params, x_m = sim_run
    truth = PlantParams.from_file()
    # Off the membrane the whole run: never within 5 mm of the contact.
    assert np.max(x_m) < m_from_mm(params.membrane_contact_position_mm - 5.0)
    out = tmp_path / 'stage.yaml'
    assert run_cli(bag, '--out', out) == 0
    text = capsys.readouterr().out
    found = _read_result(out)
    print(text)
    _assert_within(found, {'b_n': truth.stage_damping, 'k_n': truth.stage_stiffness, 'T': truth.stage_gain})
    assert found['delay_samples'] == truth.actuator_delay_samples
    assert found['m_n'] == 1.0
    # The Coulomb term is found near the file's 5 mV (the static level is 8 mV).
    assert 0.002 < found['coulomb_v'] < 0.010
    for name in ('b_n', 'k_n', 'T'):
        lo, hi = found[f'ci95.{name}']
        assert lo < found[name] < hi and (hi - lo) / 2 < 0.05 * found[name], name
        assert f'{name:<4} = ' in text
    assert found['fit_percent'] > 80 and 'VAF' in text and f'delay = {truth.actuator_delay_samples} samples' in text


def test_the_file_loads_in_the_laws_and_the_sim(sim_run, tmp_path: Path) -> None:
    """The written file is a --params-file for force_controller (the laws' nominal model) and for membrane_sim."""
    bag, _, _ = sim_run
    out = tmp_path / 'stage.yaml'
    assert run_cli(bag, '--out', out, '--max-delay', '3') == 0
    found = _read_result(out)
    flat = load_ros_params(out, 'force_controller')
    for law in ('pi', 'mb_itsmfc'):
        p = LAWS[law].schema.resolve(law_params_from_ros(flat, law))
        assert (p['b_n'], p['k_n'], p['T']) == (found['b_n'], found['k_n'], found['T'])
    # PI+DOB's observer models the identified delay (a 1-sample model on a later stage oscillates: pi_dob).
    assert LAWS['pi'].schema.resolve(law_params_from_ros(flat, 'pi'))['dob_delay_samples'] == found['delay_samples']
    assert LAWS['mf_itsmfc'].schema.resolve(law_params_from_ros(flat, 'mf_itsmfc'))['T'] == found['T']
    ait = LAWS['aitsmfc'].schema.resolve(law_params_from_ros(flat, 'aitsmfc'))
    assert ait['b_hat_min'] <= ait['b_hat0'] <= ait['b_hat_max'] and ait['k_hat0'] <= ait['k_hat_max']
    plant = PlantParams.from_file(overrides=load_ros_params(out, 'membrane_sim'))
    assert (plant.stage_damping, plant.stage_stiffness, plant.stage_gain, plant.actuator_delay_samples) == (
        found['b_n'], found['k_n'], found['T'], found['delay_samples'])
    # Nothing else of the sim changes.
    assert plant.friction_coulomb_v == PlantParams.from_file().friction_coulomb_v
    # Not overwritten without --force.
    assert run_cli(bag, '--out', out) == 2


# -- (b) the paper's stage, eq. (48), in a bag written by another tool -----------------------------

EQ48 = {'b_n': 248.4, 'k_n': 202.0, 'T': 4940.0}
EQ48_DELAY = 2
EQ48_SEED = 48


def eq48_position_mm(u_v: np.ndarray, ts_s: float, delay: int, rng: np.random.Generator) -> np.ndarray:
    """x'' + 248.4 x' + 202 x = 4940 u(t - delay ts), exact ZOH (scipy), from rest at an arbitrary encoder
    zero (3.2 mm), with 0.2 um rms noise and a 0.1 um encoder."""
    A = np.array([[0.0, 1.0], [-EQ48['k_n'], -EQ48['b_n']]])
    B = np.array([[0.0], [EQ48['T']]])
    sys_d = signal.cont2discrete((A, B, np.array([[1.0, 0.0]]), np.zeros((1, 1))), ts_s, method='zoh')
    u = np.concatenate([np.zeros(delay), u_v[:u_v.size - delay]])
    _, y, _ = signal.dlsim(sys_d[:4] + (ts_s,), u)
    x = y[:, 0] + 3.2 + 2e-4 * rng.standard_normal(u.size)
    return np.round(x / 1e-4) * 1e-4


def write_other_bag(path: Path, u_v: np.ndarray, x_m: np.ndarray, ts_s: float, cmd_topic: str, pos_topic: str
                    ) -> Path:
    """The same streams under other names, written by rosbags' own Writer (SQLite storage)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = _typestore()
    period = int(round(ts_s * 1e9))
    with Writer(path, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.SQLITE3) as w:
        cmd = w.add_connection(cmd_topic, 'sensor_msgs/msg/JointState', typestore=ts)
        pos = w.add_connection(pos_topic, 'sensor_msgs/msg/JointState', typestore=ts)
        for i, (u, x) in enumerate(zip(u_v, x_m, strict=True)):
            stamp = T0_NS + i * period
            w.write(pos, stamp, _joint_state(ts, stamp, 'rig_encoder', float(x)))
            w.write(cmd, stamp + 100_000, _joint_state(ts, stamp, 'drive', float(u)))
    return path


@pytest.mark.parametrize('excitation', ['chirp', 'prbs'])
def test_recovers_eq48_from_a_bag_of_another_tool(tmp_path: Path, capsys, excitation: str) -> None:
    rng = np.random.default_rng(EQ48_SEED)
    exc = chirp_excitation(duration_s=20.0) if excitation == 'chirp' else prbs_excitation(periods=2)
    x_m = m_from_mm(eq48_position_mm(exc.u_v, 0.001, EQ48_DELAY, rng))
    bag = write_other_bag(tmp_path / 'eq48', exc.u_v, x_m, 0.001, '/rig/drive_voltage', '/rig/encoder')
    out = tmp_path / 'eq48.yaml'
    # Without the remaps the bag has none of the graph's streams.
    assert run_cli(bag, '--out', out) == 2
    assert 'no command (/stage/command) and no position (/stage/joint_states)' in capsys.readouterr().err
    assert run_cli(bag, '--out', out, '--topic', 'command=/rig/drive_voltage', '--topic', 'position=rig/encoder') == 0
    found = _read_result(out)
    _assert_within(found, EQ48)
    assert found['delay_samples'] == EQ48_DELAY
    flat = load_ros_params(out, 'force_controller')             # PI+DOB's observer gets the 2 samples, not its 1
    assert LAWS['pi'].schema.resolve(law_params_from_ros(flat, 'pi'))['dob_delay_samples'] == EQ48_DELAY
    for name, true in EQ48.items():
        lo, hi = found[f'ci95.{name}']
        # An exact model class with white noise: the 95 % interval holds the truth (checked at 3x, the seed is fixed).
        mid = found[name]
        assert mid - 3 * (mid - lo) < true < mid + 3 * (hi - mid), (name, lo, hi)
    text = capsys.readouterr().out
    print(text)
    assert 'b_n  = ' in text


# -- (c) what it refuses ---------------------------------------------------------------------------

def _eq48_bag(tmp_path: Path, u_v: np.ndarray, streams: tuple[str, ...] = ('command', 'position')) -> Path:
    x_m = m_from_mm(eq48_position_mm(u_v, 0.001, 1, np.random.default_rng(1)))
    return write_graph_bag(tmp_path / 'bag', u_v, x_m, streams=streams)


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith('identify: '), err
    return err


def test_a_bag_without_command_or_position(tmp_path: Path, capsys) -> None:
    u = chirp_excitation(duration_s=3.0, rest_s=0.0).u_v
    for streams, missing in ((('position',), 'no command (/stage/command)'),
                             (('command',), 'no position (/stage/joint_states)')):
        bag = _eq48_bag(tmp_path / streams[0], u, streams)
        assert run_cli(bag, '--out', tmp_path / 'x.yaml') == 2
        assert missing in _one_line(capsys)
    assert not (tmp_path / 'x.yaml').exists()


def test_too_few_samples(tmp_path: Path, capsys) -> None:
    bag = _eq48_bag(tmp_path, chirp_excitation(duration_s=0.5, rest_s=0.0, f0_hz=2.0).u_v)
    assert run_cli(bag, '--out', tmp_path / 'x.yaml') == 1
    assert 'too few samples: 500 aligned' in _one_line(capsys)
    assert not (tmp_path / 'x.yaml').exists()


@pytest.mark.parametrize('case', ['constant', 'sine'])
def test_an_excitation_too_poor_to_identify(tmp_path: Path, capsys, case: str) -> None:
    """A constant command, or one sine (its gain and phase leave the fit several exact solutions)."""
    t = np.arange(8000) * 0.001
    u = np.full(t.size, 0.02) if case == 'constant' else 0.05 * np.sin(2 * np.pi * 2.0 * t)
    bag = _eq48_bag(tmp_path, u)
    assert run_cli(bag, '--out', tmp_path / 'x.yaml') == 1
    assert 'excitation too poor to identify' in _one_line(capsys)
    assert not (tmp_path / 'x.yaml').exists()


def test_an_excitation_that_leaves_the_parameters_vague_is_refused() -> None:
    """A broadband command so small that the position barely leaves the 2 um noise: wide intervals, no file."""
    exc = prbs_excitation(amplitude_v=3e-4, nbits=10, periods=3)
    rng = np.random.default_rng(2)
    x = identify.simulate_stage(248.4, 202.0, 4940.0, exc.u_v, 0.001, 1) + 2e-3 * rng.standard_normal(exc.u_v.size)
    with pytest.raises(identify.IdentificationError, match='excitation too poor to identify: 95 % intervals wider'):
        identify.fit_stage(exc.t_s, exc.u_v, np.round(x / 1e-4) * 1e-4)


@pytest.mark.parametrize('item', ['command', 'speed=/x', 'command=', 'force=/force/wrench'])
def test_a_bad_topic_remap(tmp_path: Path, capsys, item: str) -> None:
    bag = _eq48_bag(tmp_path, chirp_excitation(duration_s=3.0, rest_s=0.0).u_v)
    assert run_cli(bag, '--out', tmp_path / 'x.yaml', '--topic', item) == 2
    assert '--topic' in _one_line(capsys)


def test_the_module_runs_as_a_program(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, '-m', 'force_analysis.identify', str(tmp_path / 'nope'), '--out',
                           str(tmp_path / 'x.yaml')], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2 and proc.stderr.count('\n') == 1 and 'no such file' in proc.stderr


# -- the excitation --------------------------------------------------------------------------------

def test_the_chirp_stays_within_the_rigs_limits_on_the_nominal_stage() -> None:
    """About +-1 mm and +-20 mm/s on eq. (48), not twice that on a stage half as damped and stiff."""
    exc = chirp_excitation()
    assert np.max(np.abs(exc.u_v)) <= 1.0 and abs(exc.u_v[0]) < 1e-12 and np.all(exc.u_v[-3000:] == 0.0)
    for b, k in ((248.4, 202.0), (124.2, 101.0)):
        x = exc.predicted_position_mm(b, k)
        v = np.gradient(x, 0.001)
        assert 0.8 < np.max(np.abs(x)) < 2.5 and 15.0 < np.max(np.abs(v)) < 40.0, (b, k)
    slow = chirp_excitation(velocity_mm_s=8.0).predicted_position_mm()
    assert np.max(np.abs(np.gradient(slow, 0.001))) < 8.5
    # Shaped for displacement and speed: hundreds of encoder counts (0.1 um) still at the top of the sweep (80 Hz).
    assert np.ptp(exc.predicted_position_mm()[36_000:40_000]) > 200 * 1e-4
    # Below the slow pole k/b of (48) (0.13 Hz), which k needs, the stage moves most: the sweep is there
    # for its first 40 s * ln(0.13 / 0.05) / ln(80 / 0.05) = 5.2 s.
    assert np.max(np.abs(exc.predicted_position_mm()[:5200])) > 0.5
    with pytest.raises(ValueError, match='Nyquist'):
        chirp_excitation(f1_hz=600.0)


def test_the_prbs_is_bounded_and_zero_mean() -> None:
    exc = prbs_excitation(amplitude_v=0.05, nbits=10, clock_samples=2, periods=2)
    assert set(np.unique(exc.u_v)) == {-0.05, 0.05} and exc.u_v.size == 2 * 2 * 1023
    assert abs(exc.u_v.mean()) < 0.05 / 500
