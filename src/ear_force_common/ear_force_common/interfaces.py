"""The graph's interfaces in one place: topic names, message types, QoS, units, channel names.

Pure data (no rclpy import): the nodes turn the QoS entries into rclpy
profiles through :mod:`ear_force_ros.wiring`, the recorder (issue 4) and the
docs read the same table.

Only standard interfaces are used (common_interfaces, std_srvs,
diagnostic_msgs, rosgraph_msgs). Where a stamped scalar signal has no standard
message of its own (the desired force and its rate, the voltage command, the
controller's internal state), ``sensor_msgs/JointState`` is used as a *named,
stamped vector*: ``name[i]`` names the channel (with its unit), ``position[i]``
holds its value and ``velocity[i]``, where present, its time derivative. Every
plotting tool (PlotJuggler, Foxglove) shows such channels by name.

All values are SI: m, m/s, N, N/s, V, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as data: reliability, durability and history depth."""

    reliability: str = 'reliable'      # 'reliable' | 'best_effort'
    durability: str = 'volatile'       # 'volatile' | 'transient_local'
    depth: int = 100


STREAM = QosSpec('reliable', 'volatile', 1000)
"""1 kHz sample streams: reliable (lockstep must lose nothing), a 1 s history. With KEEP_LAST a reliable
writer drops what a stalled reader has not acknowledged once its history is full: at 100 samples a
recorder that stalled for 0.15 s while lockstep ran at 1.5 kHz lost 231 samples (seen once)."""
LATCHED = QosSpec('reliable', 'transient_local', 1)
"""State that a late joiner must still get (active law, profile status)."""
VIEW = QosSpec('best_effort', 'volatile', 10)
"""A viewer's readers (the live view's of force_controller/view, an experiment session's of the commands in real
time): best effort, so a writer never waits for it or resends to it; a viewer that falls behind loses samples,
the loop and the bag do not."""
VIEW_STREAM = QosSpec('reliable', 'volatile', 50)
"""The controller's decimated view stream (50 Hz): reliable for the recorder (a viewer reads it best effort), a 1 s
history."""
DIAGNOSTICS = QosSpec('reliable', 'volatile', 10)
CLOCK = QosSpec('reliable', 'volatile', 100)
"""/clock as published by membrane_sim in lockstep (rclpy's own /clock reader is best effort: compatible)."""


RECORDER_READER_DEPTH = 30_000
"""The history of every recorder subscription (30 s at 1 kHz; the writers keep their QoS depth). A reader's
history is where a stalled recorder loses samples: a 1 s stall of a SingleThreadedExecutor reader of 3000
messages kept 2553-2601 at depth 1000 and all 3000 at 10 000 or 30 000, the writer at 1000 and no more memory
(maxrss 67.1 vs 67.3 MB; Fast DDS allocates on demand). The lockstep graph runs faster than real time and does
not wait for the recorder."""
SIM_TIME_WRITER_HISTORY_S = 30.0
"""On sim time (lockstep) the writers of the sample streams keep this many seconds of samples at the topic's rate
(:meth:`Topic.writer_depth`; 30 000 at 1 kHz, the recorder's reader depth). Lockstep runs as fast as the machine
allows and waits only for the controller's answer, so a reader process that gets no CPU for a while (its DDS threads
acknowledge nothing) falls behind by whole seconds; a reliable KEEP_LAST writer drops what a reader has not
acknowledged once its history is full. Measured 2026-12-25 (2 cores), a reader process SIGSTOPped while a writer sent
JointStates at ~2 kHz: for 2 s, history 1000 lost 3346-3355 of 12 000, 5000 and 30 000 none; for 10 s, 1000 lost
14 950 of 30 000, 30 000 none, the writer's maxrss 70.7 -> 77.0 MB (Fast DDS allocates on demand). In a lockstep
graph with the supervisor and the recorder stopped 3 s the bag lacked 1000-1300 of 2200-2400 force samples, and the
run still ended "finished" (tests/test_lockstep_stall.py). Real time keeps the topic's depth: a deep history there
made publish() wait once for 1 s when a reader stopped, and the loop must never wait for an observer."""
SAFETY_READER_DEPTH = 10
"""The reader history of the safety state (safety/tripped, safety/status, force_controller/enabled): every change
kept, see :attr:`Topic.reader_depth`."""


@dataclass(frozen=True)
class Topic:
    """One topic of the graph."""

    name: str
    type: str
    qos: QosSpec
    rate_hz: float | None
    publisher: str
    description: str
    reader_depth: int | None = None
    """The history a reader keeps, where it must exceed the writer's (``ros.qos(topic, reader=True)``); None: the
    QoS depth. The safety state's readers keep every change: with the latched depth 1 a reader whose executor was
    behind took a trip and a Bool(false) another process sent right after it in one go, and saw only the false
    (the controller stayed enabled, 2026-12-24; the stage guards had the same reader)."""

    def writer_depth(self, sim_time: bool) -> int:
        """The history of this topic's writer: on sim time (lockstep) :data:`SIM_TIME_WRITER_HISTORY_S` of samples at
        the topic's rate where that is deeper than its QoS depth; in real time (or for a topic without a rate) the
        QoS depth."""
        if not sim_time or not self.rate_hz:
            return self.qos.depth
        return max(self.qos.depth, math.ceil(SIM_TIME_WRITER_HISTORY_S * self.rate_hz))

    @property
    def publishers(self) -> tuple[str, ...]:
        """The node names that may publish it, from ``publisher``: 'force_sensor | membrane_sim' ->
        ('force_sensor', 'membrane_sim')."""
        return tuple(part.split()[0] for part in self.publisher.split('|') if part.strip())

    @property
    def recorded(self) -> str:
        """The absolute name a bag of the graph (no namespace) holds it under: '/force/wrench'."""
        return '/' + self.name.lstrip('/')


JOINT_STATES = Topic(
    'stage/joint_states', 'sensor_msgs/msg/JointState', STREAM, 1000.0, 'usm_driver | membrane_sim',
    "stage encoder: name ['stage'], position [m] (positive towards the membrane), velocity [m/s] "
    '(backward difference of the encoder); stamp = sample time')
WRENCH = Topic(
    'force/wrench', 'geometry_msgs/msg/WrenchStamped', STREAM, 1000.0, 'force_sensor | membrane_sim',
    'measured contact force: force.z [N] along the tool axis, pushing positive, frame_id "tool"; '
    'stamp = sample time')
DESIRED = Topic(
    'force/desired', 'sensor_msgs/msg/JointState', STREAM, 1000.0, 'trajectory_server',
    "desired force: name ['desired_force_n'], position [N], velocity [N/s] (analytic rate); "
    'stamp = the time it is desired for')
COMMAND = Topic(
    'stage/command', 'sensor_msgs/msg/JointState', STREAM, 1000.0, 'force_controller',
    "voltage command: name ['voltage_v'], position [V] for the C-867 analog input; stamp = the stamp "
    'of the force sample it answers (end-to-end latency, lockstep step matching)')
CONTROLLER_STATE = Topic(
    'force_controller/state', 'sensor_msgs/msg/JointState', STREAM, 1000.0, 'force_controller',
    'controller internals per step, channels STATE_CHANNELS; stamp = the force sample')
CONTROLLER_VIEW = Topic(
    'force_controller/view', 'sensor_msgs/msg/JointState', VIEW_STREAM, 50.0, 'force_controller',
    "for viewers (the live view), at force_controller's view.rate_hz (50 Hz) by sample stamp: one step's inputs "
    'and outputs in one message, channels VIEW_CHANNELS; stamp = the force sample')
CONTROLLER_LAW = Topic(
    'force_controller/law', 'std_msgs/msg/String', LATCHED, None, 'force_controller',
    'the active law (pi | mb_itsmfc | mf_itsmfc | aitsmfc | cs_itsmfc), latched')
TRAJECTORY_STATUS = Topic(
    'trajectory_server/status', 'std_msgs/msg/String', LATCHED, None, 'trajectory_server',
    'idle | running | finished | stopped, and the profile, as "status: profile"; latched')
DIAGNOSTICS_TOPIC = Topic(
    '/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', DIAGNOSTICS, 1.0, 'every node',
    'OK/WARN/ERROR with achieved rate, deadline misses, timeouts, trips')
CLOCK_TOPIC = Topic(
    '/clock', 'rosgraph_msgs/msg/Clock', CLOCK, 1000.0, 'membrane_sim (lockstep only)',
    'simulation time; advanced one sample at a time in lockstep')

SAFETY_TRIPPED = Topic(
    'safety/tripped', 'std_msgs/msg/Bool', LATCHED, None, 'safety_supervisor',
    'true while a safety trip is latched (force limit, watchdog, NaN, limit, e-stop): drivers hold '
    '0 V / retract, the controller disables itself; false after safety/reset; latched',
    reader_depth=SAFETY_READER_DEPTH)
SAFETY_STATUS = Topic(
    'safety/status', 'diagnostic_msgs/msg/DiagnosticStatus', LATCHED, None, 'safety_supervisor',
    'the trip state with its reason and the values that caused it (level ERROR while tripped); latched',
    reader_depth=SAFETY_READER_DEPTH)

CONTROLLER_ENABLED = Topic(
    'force_controller/enabled', 'std_msgs/msg/Bool', LATCHED, None, 'force_controller',
    'whether the controller drives the stage (false: it commands 0 V); published at start and on every change; '
    'the drivers re-arm a tripped guard only while this is false; latched',
    reader_depth=SAFETY_READER_DEPTH)

GUARD_ARMED = Topic(
    'stage/armed', 'std_msgs/msg/Bool', LATCHED, None, 'membrane_sim | usm_driver',
    "whether the actuator's guard passes the controller's commands (false: 0 V or a retract, before the "
    "supervisor's first cleared state and after any trip until it re-arms); on every change; latched")

TOPICS: tuple[Topic, ...] = (JOINT_STATES, WRENCH, DESIRED, COMMAND, CONTROLLER_STATE, CONTROLLER_VIEW, CONTROLLER_LAW,
                             CONTROLLER_ENABLED, GUARD_ARMED, TRAJECTORY_STATUS, DIAGNOSTICS_TOPIC, CLOCK_TOPIC,
                             SAFETY_TRIPPED, SAFETY_STATUS)

COMMANDER_NODE = 'force_controller'
"""The one node allowed to publish stage/command (the actuator side trips on any other publisher)."""
SUPERVISOR_NODE = 'safety_supervisor'
"""The one node allowed to publish safety/tripped and safety/status."""

STAGE_JOINT = 'stage'
TOOL_FRAME = 'tool'
DESIRED_CHANNEL = 'desired_force_n'
COMMAND_CHANNEL = 'voltage_v'
STEP_CHANNELS: tuple[str, ...] = (
    'e_f_n', 'e_f_dot_n_per_s', 's', 'lambda_hat', 'm_hat', 'b_hat', 'k_hat', 'u_v',
    'enabled', 'period_s', 'compute_s', 'lateness_s')
"""What one controller step gave: the law's signals (NaN where a law has none: PI has no s), whether the output
is enabled, and its timing: wall time since the previous step, the law's compute time, and wall time from the
sample stamp to the command (real time only)."""
STEP_INPUTS: tuple[str, ...] = ('force_n', 'desired_force_n', 'position_m')
"""What the step used: the force sample's force.z, the desired force as the input gate passed it (NaN while the
controller has none yet: the law then steps on 0 N), and the encoder position."""
STATE_CHANNELS: tuple[str, ...] = STEP_CHANNELS + STEP_INPUTS
"""force_controller/state channels: STEP_CHANNELS, then STEP_INPUTS (appended 2026-12-23; a bag from before has
the first twelve only). One message per step with the step's inputs and outputs, so an observer of the loop
(the launcher in real time) reads one 1 kHz stream instead of five."""

VIEW_INPUTS: tuple[str, ...] = ('force_n', 'desired_force_n', 'desired_force_rate_n_per_s', 'position_m',
                                 'velocity_m_per_s')
VIEW_CHANNELS: tuple[str, ...] = VIEW_INPUTS + STEP_CHANNELS
"""force_controller/view channels: what the step used (the force sample's force.z, the desired force and its rate
as the controller's input gate passed them, the encoder's position and velocity, NaN where the driver gives
none), then the STEP_CHANNELS of the same step (its command is ``u_v``)."""

# Services (std_srvs) and their names, relative to the node.
SRV_ENABLE = 'force_controller/enable'        # std_srvs/SetBool: False -> 0 V; True refused (operator token)
SRV_TRAJ_START = 'trajectory_server/start'    # std_srvs/Trigger
SRV_TRAJ_STOP = 'trajectory_server/stop'      # std_srvs/Trigger
SRV_SIM_START = 'membrane_sim/start'          # std_srvs/Trigger: lockstep start (autostart: false)
SRV_SIM_RESET = 'membrane_sim/reset'          # std_srvs/Trigger: fresh plant (seed parameter); lockstep: pause
SRV_CTRL_RESET = 'force_controller/reset'     # std_srvs/Trigger: the active law from scratch, current parameters
SRV_SAFETY_RESET = 'safety/reset'             # std_srvs/Trigger: refused; a reset needs the operator token
SRV_SAFETY_ESTOP = 'safety/estop'             # std_srvs/Trigger: the supervisor trips at once (usm_driver: #24 on it)
SRV_DRIVER_ESTOP = 'usm_driver/estop'         # std_srvs/Trigger: #24 at the C-867 directly (the rig's own stop)
SRV_TARE = 'force_sensor/tare'                # std_srvs/Trigger: zero the force at rest

SAMPLE_TIME_NS = 1_000_000
"""The graph's sample period: 1 ms (the paper's dSPACE loop)."""


def sample_index(stamp_ns: int, period_ns: int = SAMPLE_TIME_NS) -> int:
    """The sample number of a stamp (sim time starts at sample 0 = 0 ns)."""
    return (stamp_ns + period_ns // 2) // period_ns


def sample_time_s(k: int, period_s: float = SAMPLE_TIME_NS / 1e9) -> float:
    """Sample k's time in seconds, computed exactly as the offline runner does (k * t_s)."""
    return k * period_s


def markdown() -> str:
    """The interface table of docs/interfaces.md, generated from this module."""
    lines = ['| topic | type | QoS | rate | publisher | content |', '|---|---|---|---|---|---|']
    for t in TOPICS:
        q = f'{t.qos.reliability}, {t.qos.durability}, depth {t.qos.depth}'
        rate = '—' if t.rate_hz is None else f'{t.rate_hz:g} Hz'
        lines.append(f'| `{t.name}` | `{t.type}` | {q} | {rate} | {t.publisher} | {t.description} |')
    lines += ['', '`force_controller/state` channels, in order: ' + ', '.join(f'`{c}`' for c in STATE_CHANNELS)
              + '.', '', '`force_controller/view` channels, in order: ' + ', '.join(f'`{c}`' for c in VIEW_CHANNELS)
              + '.', '', '| service | type | what |', '|---|---|---|',
              f'| `{SRV_ENABLE}` | `std_srvs/srv/SetBool` | false (anyone): the controller commands 0 V; true: '
              'refused, enabling needs the operator token (`enable_token` with `enabled: true`, '
              '`python -m ear_force_safety.operator enable`), then the law restarts from 0 V |',
              f'| `{SRV_TRAJ_START}` | `std_srvs/srv/Trigger` | start the profile set by the parameters |',
              f'| `{SRV_TRAJ_STOP}` | `std_srvs/srv/Trigger` | stop it (desired force 0 N) |',
              f'| `{SRV_SIM_START}` | `std_srvs/srv/Trigger` | lockstep with `autostart: false`: start stepping '
              '(and resume after a reset) |',
              f'| `{SRV_SIM_RESET}` | `std_srvs/srv/Trigger` | a fresh plant at rest, drawn from the `seed` parameter; '
              'lockstep: pauses until the next start, whose first sample comes two samples on (so the '
              "trajectory_server's pre-published next sample is never used) |",
              f'| `{SRV_CTRL_RESET}` | `std_srvs/srv/Trigger` | the active law from scratch with the current '
              'parameters (no bumpless handover: a new run) |',
              f'| `{SRV_SAFETY_RESET}` | `std_srvs/srv/Trigger` | refused: clearing a latched trip needs the operator '
              'token (parameter `reset_token`, `python -m ear_force_safety.operator reset`; refused while its cause '
              'persists or the controller is enabled) |',
              f'| `{SRV_SAFETY_ESTOP}` | `std_srvs/srv/Trigger` | the supervisor trips at once (`estop`): 0 V '
              'everywhere, the guards retract, usm_driver sends the C-867 `#24` on the trip |',
              f'| `{SRV_DRIVER_ESTOP}` | `std_srvs/srv/Trigger` | usm_driver: `#24` to the C-867 at once, 0 V apart '
              "from the guard's retract until the next activate (without the supervisor's hop; it does not latch a "
              'trip at the supervisor) |',
              f'| `{SRV_TARE}` | `std_srvs/srv/Trigger` | force_sensor: zero the force from samples at rest '
              '(refused in contact or while the signal moves) |']
    return '\n'.join(lines) + '\n'


if __name__ == '__main__':
    print(markdown(), end='')
