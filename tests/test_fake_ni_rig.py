"""The daq path against the fake NI rig (issue 14): usm_driver's and force_sensor's daq backends, unchanged,
through ``ear_force_fakes.fake_nidaqmx`` to the rig's board and plant, and the faults the daq path exists for.

The rig runs in a thread of the test process here (its clock is the wall clock); the graph test runs it as
its own process, as on the bench. Reaction times are printed (``-s``) and bounded only loosely: they are
measured on a shared machine, and the bound that matters, "never before the timeout, 0 V after it", is exact.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
from nidaqmx.error_codes import DAQmxErrors
from nidaqmx.errors import DaqError

from ear_force_common.params import ParamError, find_config
from ear_force_fakes import fake_nidaqmx as nd
from ear_force_fakes.fake_ni_rig import AI_RANGE_V, ENV, Rig, RigModel, send_fault
from force_sensor.calibration import Calibration
from force_sensor.daq_backend import DaqBackend as ForceDaq
from force_sensor.frame import OVERRANGE
from force_sensor.pipeline import ForcePipeline, PipelineConfig
from membrane_sim.plant import Plant, PlantParams
from usm_driver.daq import DaqBackend as StageDaq
from usm_driver.driver import Driver

pytestmark = pytest.mark.serial     # fake devices timed on wall time: not beside another worker

CAL = Calibration.from_file(find_config('calibration/fs1500ns_example.yaml'))
RES_M = 1e-7
NOT_THE_WATCHDOG_S = 5.0
"""The AO watchdog of a test that is not about it: a stall of this time-shared test process must not expire it
(the bench 10 ms did, once in CI, mid-way through the backends test)."""


def _model(seed: int = 1) -> RigModel:
    return RigModel(Plant(PlantParams.from_file().replace(actuator_delay_samples=0), seed=seed), CAL, RES_M)


@pytest.fixture
def rig(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """A running rig (its sample clock in a thread) that fake_nidaqmx finds through the environment."""
    path = str(tmp_path / 'rig.sock')
    r = Rig(_model(), path)
    monkeypatch.setenv(ENV, path)
    thread = threading.Thread(target=r.run, daemon=True)
    thread.start()
    yield r
    r.stop.set()
    thread.join(5.0)
    r.close()


def _wait_edges(r: Rig, n: int) -> None:
    k = r.model.k + n
    while r.model.k < k:
        time.sleep(0.001)


def test_an_output_written_after_edge_k_drives_the_plant_from_edge_k_plus_1() -> None:
    """The hardware-timed single point: the delay of eq. (2)'s sampled loop is the board's, one sample."""
    m = _model()
    x0 = float(m.plant.x)
    m.edge(0.0)
    assert m.output_v == 0.0 and float(m.plant.x) == pytest.approx(x0)     # nothing written yet: 0 V
    m.written_v = 2.0                                                     # the host writes after edge 0
    assert m.output_v == 0.0
    m.edge(0.001)                                                         # edge 1 puts it out
    assert m.output_v == 2.0 and float(m.plant.x) > x0
    m.analog_cut = True                                                   # the C-867 cut its analog input
    m.edge(0.002)
    assert m.output_v == 0.0


def test_the_stage_and_sensor_backends_read_the_rigs_plant(rig: Rig) -> None:
    """Counts are the plant's position at 0.1 um, AI volts give the plant's force through the unit's calibration."""
    stage = StageDaq(None, watchdog_s=NOT_THE_WATCHDOG_S, nidaqmx_module=nd)
    force = ForceDaq('Dev1/ai0', task_factory=nd.Task)
    stage.open()
    force.open()
    stage.enable()
    positions, raw = [], []
    for i in range(400):                   # 0.4 s at +0.05 V: the stage moves onto the membrane
        positions.append(stage.read())
        stage.write(0.05)
        if i % 100 == 99:
            raw.append(force.read())       # as force_sensor's reader thread does, all the time
    truth_m = float(rig.model.plant.x) * 1e-3
    rig.stop.set()                         # the board's clock stops: what it sampled is all there is
    time.sleep(0.05)
    edges = rig.model.k
    while len(batch := force.read()):      # the AI buffered every edge since it started, in order
        raw.append(batch)
    stage.close()
    force.close()
    assert np.all(np.diff(positions) >= 0) and positions[-1] > 20 * RES_M, positions[-1]
    assert positions[-1] == pytest.approx(truth_m, abs=0.05e-3)           # within a few edges of motion
    n = sum(len(b) for b in raw)
    assert edges - 5 <= n <= edges and not any(np.any(b.flags & OVERRANGE) for b in raw), (n, edges)
    pipeline = ForcePipeline(CAL, force.raw_unit, PipelineConfig())
    out = [pipeline.process(b, time.monotonic_ns()) for b in raw]
    assert all(o.fault is None for o in out)
    assert out[-1].force_n[-1] > 0.005                                    # the tool pressed the membrane
    assert out[-1].force_n[-1] == pytest.approx(float(rig.model.plant.f_true), abs=0.005)


def test_the_watchdog_drives_zero_volts_when_the_host_stops_writing(rig: Rig) -> None:
    """Daq fault 1: the host stops writing. The rig forces 0 V at the first edge past the timeout, never before."""
    timeout_s = 0.01
    stage = StageDaq(None, watchdog_s=timeout_s, nidaqmx_module=nd)
    stage.open()
    stage.enable()
    for _ in range(50):
        stage.read()
        stage.write(0.5)
    t_last = time.monotonic()
    while not rig.model.watchdog.expired and time.monotonic() - t_last < 1.0:
        time.sleep(0.001)                  # the host stalls (a hung driver)
    expiry = rig.model.watchdog.expiries
    assert len(expiry) == 1, 'the watchdog never expired'
    _wait_edges(rig, 2)
    assert rig.model.written_v == 0.5 and rig.model.output_v == 0.0       # still written, not output
    print(f'\nwatchdog {timeout_s * 1e3:g} ms: 0 V {expiry[0] * 1e3:.2f} ms after the last write')
    assert timeout_s <= expiry[0] < timeout_s + 0.05
    with pytest.raises(DaqError) as err:                                  # NI's behaviour: the next write fails
        stage.write(0.5)
    assert err.value.error_code == DAQmxErrors.WRITE_FAILED_BECAUSE_WATCHDOG_EXPIRED.value
    stage.stop()


def test_a_killed_host_leaves_its_last_output_until_the_watchdog_cuts_it(rig: Rig) -> None:
    """A driver process that dies closes its tasks without writing 0 V: the output keeps the last value (as a
    board's does) until the watchdog expires; nothing else in the PC can stop it then."""
    stage = StageDaq(None, watchdog_s=0.05, nidaqmx_module=nd)     # 50 ms: room for the check that it still drives
    stage.open()
    stage.enable()
    for _ in range(30):
        stage.read()
        stage.write(0.3)
    for task in (stage.ao, stage.ci, stage.wd):   # the process is gone: its sockets close, no STOP, no 0 V
        task._link.sock.close()
    _wait_edges(rig, 3)
    assert not rig.model.watchdog.expired and rig.model.output_v == 0.3      # still driven
    t0 = time.monotonic()
    while not rig.model.watchdog.expired and time.monotonic() - t0 < 1.0:
        time.sleep(0.001)
    _wait_edges(rig, 2)
    assert rig.model.watchdog.expired and rig.model.output_v == 0.0
    assert 0.05 <= rig.model.watchdog.expiries[0] < 0.1


def test_a_driver_loop_that_misses_the_watchdog_faults_and_leaves_zero_volts(rig: Rig) -> None:
    """The Driver around the daq backend: a write refused after an expiry is a fault of the link, 0 V, stop."""
    faults: list[str] = []
    stage = StageDaq(None, watchdog_s=0.01, nidaqmx_module=nd)
    d = Driver(stage, {}, on_fault=faults.append)
    d.configure()
    d.activate()
    with d._io:                           # hold the loop, as a stalled process would, past the watchdog
        t0 = time.monotonic()
        while not rig.model.watchdog.expired and time.monotonic() - t0 < 1.0:
            time.sleep(0.001)
    t0 = time.monotonic()
    while not faults and time.monotonic() - t0 < 2.0:
        time.sleep(0.005)
    assert faults and 'watchdog' in faults[0], faults
    assert rig.model.output_v == 0.0
    d.shutdown()


def test_a_frozen_encoder_reads_one_count_while_the_plant_moves(rig: Rig) -> None:
    """Daq fault 2 at the board: the counter keeps its last count (cut A/B lines) while the stage moves on."""
    stage = StageDaq(None, watchdog_s=NOT_THE_WATCHDOG_S, nidaqmx_module=nd)
    stage.open()
    stage.enable()
    send_fault(rig.path, 'encoder_freeze')
    _wait_edges(rig, 2)
    x0 = float(rig.model.plant.x)
    reads = []
    for _ in range(200):
        reads.append(stage.read())
        stage.write(0.2)
    stage.stop()
    assert len(set(reads)) == 1 and float(rig.model.plant.x) > x0 + 0.01


@pytest.mark.parametrize('fault', ['force_saturate', 'force_open'])
def test_a_saturated_or_open_force_input(rig: Rig, fault: str) -> None:
    """Daq faults 3 and 4 at the sensor: a saturated input is an overrange fault at its first sample;
    an open bridge reads the amplifier's zero (about 0 N) whatever the contact, which no sensor-side check
    can tell from a tool off the membrane: the graph test shows what stops the stage then."""
    force = ForceDaq('Dev1/ai0', task_factory=nd.Task)
    force.open()
    pipeline = ForcePipeline(CAL, force.raw_unit, PipelineConfig())
    _wait_edges(rig, 20)
    assert pipeline.process(force.read(), time.monotonic_ns()).fault is None
    rig.model.plant.x = rig.model.plant.contact_mm + 0.5                 # the tool pressed into the membrane
    rig.model.plant.v = 0.0
    _wait_edges(rig, 5)
    pressed = pipeline.process(force.read(), time.monotonic_ns())
    assert pressed.fault is None and pressed.force_n[-1] > 0.03
    send_fault(rig.path, fault)
    k_fault = rig.model.k
    _wait_edges(rig, 20)
    batch = force.read()
    out = pipeline.process(batch, time.monotonic_ns())
    force.close()
    if fault == 'force_saturate':
        assert batch.raw.max() == AI_RANGE_V and out.fault is not None and 'overrange' in out.fault.lower(), out
        n_ok = len(out.force_n)
        print(f'\n{fault}: fault after {n_ok} published samples of the batch (fault sent at edge {k_fault})')
    else:
        assert out.fault is None and abs(float(np.median(out.force_n[-10:]))) < 0.01, out.force_n[-10:]
        assert float(rig.model.plant.f_true) > 0.03                        # while the tool still presses


def test_fake_nidaqmx_needs_a_rig(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv(ENV, raising=False)
    task = nd.Task('t')
    task.ai_channels.add_ai_voltage_chan('Dev1/ai0')
    with pytest.raises(DaqError, match=ENV):
        task.start()
    monkeypatch.setenv(ENV, str(tmp_path / 'nothing.sock'))
    with pytest.raises(DaqError, match='no rig at'):
        task.start()


def test_the_nidaqmx_module_parameter_accepts_only_known_modules() -> None:
    from ear_force_common.daq import import_nidaqmx

    assert import_nidaqmx('ear_force_fakes.fake_nidaqmx') is nd
    with pytest.raises(ParamError, match='allowed: nidaqmx, ear_force_fakes.fake_nidaqmx'):
        import_nidaqmx('os')


@pytest.mark.parametrize('fault, at_s, reason', [
    ('encoder_freeze', 1.0, 'encoder_frozen'),     # on the S-curve's rise: the force moves, the encoder does not
    ('encoder_freeze', 2.5, None),                 # at rest in contact: the force loop holds, nothing to see
    ('force_saturate', 2.5, 'force_stale'),
    ('force_open', 2.5, 'force_lost'),
])
def test_a_board_fault_mid_run_trips_the_supervisor(fault: str, at_s: float, reason: str | None) -> None:
    """Daq faults 2-4, closed loop and deterministic: AITSMFC (Table I) on the 0.2 N S-curve through the rig's
    board (counter counts, AI volts, the output latched at the next edge), force_sensor's pipeline (its overrange
    fault ends the stream), the driver guard's 5 ms command watchdog and the supervisor core with
    config/safety.yaml, sample by sample, on the board's clock. The reaction time is counted in samples.

    A frozen encoder at rest in steady contact is not found (``reason`` None): the force loop stays closed
    on the force sensor and the force does not move; the supervisor finds it once the force moves 30 mN."""
    from ear_force_safety.core import Supervisor
    from force_controller.core import Measurement
    from force_controller.laws import make_law
    from force_sensor.pipeline import Batch
    from trajectory_server.profiles import SCurve

    m = _model(seed=4)
    law, sup, profile = make_law('aitsmfc'), Supervisor(), SCurve(duration_s=4.0)
    pipeline = ForcePipeline(CAL, 'V', PipelineConfig())
    ts, k_fault = 0.001, int(round(at_s / 0.001))
    meas = Measurement(0.0, 0.0, 0.0, 0.0, 0.0)
    peak, x_prev, trip, k, silent = 0.0, 0.0, None, 0, 0
    command_timeout = int(round(sup.p['command_timeout_s'] / ts))
    for k in range(int(profile.duration_s / ts)):
        t = k * ts
        if k == k_fault:
            m.fault = fault
        counts, volts, _ = m.edge(t)
        x_m = counts * RES_M
        flags = np.array([OVERRANGE if abs(volts) >= AI_RANGE_V * 0.999 else 0], dtype=np.uint8)   # as DAQmx
        out = pipeline.process(Batch(np.array([k * 1_000_000]), np.array([volts]), flags, k * 1_000_000),
                               k * 1_000_000)
        trip = sup.on_position(x_m, (x_m - x_prev) / ts, t)
        x_prev = x_m
        if trip is None and len(out.force_n):            # a faulted sensor publishes nothing more
            trip = sup.on_force(float(out.force_n[0]), t)
        trip = trip or sup.check(t)
        peak = max(peak, float(m.plant.f_true))
        if trip is not None:
            break
        if not len(out.force_n):                         # no force sample: the controller does not step, and
            silent += 1                                  # the driver's guard puts 0 V out after command_timeout_s
            m.written_v = 0.0 if silent >= command_timeout else m.written_v
            continue
        meas.time_s, meas.position_m, meas.force_n = t, x_m, float(out.force_n[0])
        meas.desired_force_n, meas.desired_force_rate_n_per_s = profile.evaluate(t)
        m.written_v = law.step(meas)
    if reason is None:
        assert trip is None, trip
        print(f'\n{fault} at {at_s} s: not found in {profile.duration_s - at_s:.1f} s, peak contact force {peak:.4f} N')
        return
    assert trip is not None and trip.reason == reason, trip
    reaction_ms = (k - k_fault) * ts * 1e3
    print(f'\n{fault} at {at_s} s: {trip.reason} {reaction_ms:.0f} ms after the fault, peak contact force '
          f'{peak:.4f} N')
    assert k >= k_fault and peak < 0.3, (k, peak)         # nothing tripped before the fault, the limit held


def test_a_task_at_another_rate_is_refused_not_served_at_1_khz() -> None:
    task = nd.Task('t')
    task.ai_channels.add_ai_voltage_chan('Dev1/ai0')
    with pytest.raises(DaqError, match='runs at 1000 Hz, not 2000 Hz'):
        task.timing.cfg_samp_clk_timing(2000.0)
