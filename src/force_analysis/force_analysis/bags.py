"""Read this graph's rosbag2 bags (MCAP or SQLite): no ROS installation needed.

:func:`read_run` returns the streams the analysis needs (force, desired force,
encoder, command, controller state) and the run metadata the recorder stored,
and raises :class:`BagReadError` with a one-line message naming the file and
the problem for anything that is not a readable bag of this graph.

Two paths give the same result (``tests/test_bags.py`` checks it value for value):

* the fast path (:mod:`force_analysis.fastbag`) for indexed MCAP files: the
  ``mcap`` library reads the chunk and message indexes, and numpy decodes the
  few numbers each stream needs straight from the CDR bytes, a chunk at a time
  (bounded memory). The field offsets come from ``rosbags`` itself, so nothing
  about the CDR layout is hand-coded.
* ``rosbags`` ``AnyReader`` with full deserialisation, for everything else:
  SQLite bags, unindexed or damaged MCAP files. It also produces the one-line
  errors.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ear_force_common import interfaces as itf

from . import fastbag


class BagReadError(RuntimeError):
    """A bag that cannot be read; the message names the path and the problem."""


class Series(Mapping[int, float]):
    """A stream as sorted stamps [ns] and values: a read-only ``{stamp_ns: value}`` map backed by arrays.

    Duplicate stamps keep the last value received, as a dict would.
    """

    def __init__(self, stamps: np.ndarray | None = None, values: np.ndarray | None = None) -> None:
        s = np.zeros(0, dtype=np.int64) if stamps is None else np.asarray(stamps, dtype=np.int64)
        v = np.zeros(0, dtype=float) if values is None else np.asarray(values, dtype=float)
        if s.size > 1 and np.any(np.diff(s) <= 0):
            order = np.argsort(s, kind='stable')
            s, v = s[order], v[order]
            keep = np.append(s[1:] != s[:-1], True)        # the last of each run of equal stamps
            s, v = s[keep], v[keep]
        self.stamps, self.values = s, v

    def __getitem__(self, stamp: int) -> float:
        i = int(np.searchsorted(self.stamps, stamp))
        if i < self.stamps.size and self.stamps[i] == stamp:
            return float(self.values[i])
        raise KeyError(stamp)

    def __iter__(self) -> Iterator[int]:
        return iter(self.stamps.tolist())

    def __len__(self) -> int:
        return int(self.stamps.size)


@dataclass
class RunData:
    """What one bag holds, by stamp [ns]."""

    path: Path
    force: Series = field(default_factory=Series)
    desired: Series = field(default_factory=Series)
    desired_rate: Series = field(default_factory=Series)
    position: Series = field(default_factory=Series)
    velocity: Series = field(default_factory=Series)
    command: Series = field(default_factory=Series)
    state: dict[str, np.ndarray] = field(default_factory=dict)
    state_stamps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    status: list[str] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    received: dict[str, int] = field(default_factory=dict)
    missing: list[str] = field(default_factory=list)
    reader: str = ''
    """'fast' (columnar MCAP) or 'rosbags' (full deserialisation): which path read it."""
    topics: dict[str, str] = field(default_factory=dict)
    """Role -> the topic it was read from (:data:`ROLES`, remapped)."""
    types: dict[str, str] = field(default_factory=dict)
    """Role -> the message type it was read from (roles whose topic the bag lacks are not in it)."""
    notes: list[str] = field(default_factory=list)
    """What reading had to assume, one line each (a stream stamped with the log time ...)."""

    @property
    def profile_start_ns(self) -> int | None:
        """The profile's t = 0 as the trajectory_server announced it (None if it never did)."""
        for s in self.status:
            if s.startswith('running') and ' @ ' in s:
                return int(s.rsplit(' @ ', 1)[1])
        return None

    @property
    def start_ns(self) -> int:
        """The profile's t = 0 as the trajectory_server announced it (0 if it never did)."""
        start = self.profile_start_ns
        return 0 if start is None else start

    def time_origin(self) -> tuple[int, str | None]:
        """The stamp [ns] that is t = 0 for the analysis, and a warning when it is not the profile's start.

        The trajectory_server's announced start where the bag has it; else the first force sample
        (a bag of another tool stamps in Unix time: counted from 0 its S-curve window would be empty).
        """
        start = self.profile_start_ns
        if start is not None:
            return start, None
        if len(self.force):
            first = int(self.force.stamps[0])
            return first, (f'no profile start in the bag ({F_STATUS}): time counts from the first force sample '
                           f'(stamp {first} ns = t 0)')
        return 0, f'no profile start in the bag ({F_STATUS}) and no force sample: time counts from stamp 0'


F_WRENCH, F_DESIRED, F_JOINTS, F_COMMAND = (t.recorded for t in (itf.WRENCH, itf.DESIRED, itf.JOINT_STATES,
                                                                   itf.COMMAND))
F_STATE, F_STATUS = itf.CONTROLLER_STATE.recorded, itf.TRAJECTORY_STATUS.recorded
N_STEP = len(itf.STEP_CHANNELS)
"""The controller state's step channels, the part of it both readers keep."""
WANTED = (F_WRENCH, F_DESIRED, F_JOINTS, F_COMMAND, F_STATE, F_STATUS)

ROLES: dict[str, str] = {'force': F_WRENCH, 'desired': F_DESIRED, 'position': F_JOINTS, 'command': F_COMMAND}
"""The streams the analysis reads, by role, and the graph's own topic for each (``--topic ROLE=/NAME`` remaps them)."""

T_WRENCH_STAMPED, T_WRENCH = itf.WRENCH.type, 'geometry_msgs/msg/Wrench'
T_FLOAT64, T_JOINT_STATE = 'std_msgs/msg/Float64', itf.JOINT_STATES.type


def parse_topic_remaps(items: list[str] | None) -> dict[str, str]:
    """``['force=/ft/wrench', ...]`` as ``{'force': '/ft/wrench'}``; ValueError with one line for a bad item.

    A remap names one of :data:`ROLES` and an absolute topic (a leading ``/`` is added if missing).
    """
    out: dict[str, str] = {}
    for item in items or []:
        role, sep, topic = item.partition('=')
        role, topic = role.strip(), topic.strip()
        if not sep or not topic:
            raise ValueError(f'--topic {item!r}: expected ROLE=/TOPIC (roles: {", ".join(ROLES)})')
        if role not in ROLES:
            raise ValueError(f'--topic {item!r}: unknown role {role!r} (roles: {", ".join(ROLES)})')
        if role in out:
            raise ValueError(f'--topic {item!r}: role {role!r} remapped twice')
        out[role] = topic if topic.startswith('/') else '/' + topic
    return out


def _topics(remaps: Mapping[str, str] | None) -> dict[str, str]:
    """Role -> topic for one read: the graph's names, overridden by ``remaps``."""
    unknown = set(remaps or {}) - set(ROLES)
    if unknown:
        raise ValueError(f'unknown stream role(s) {sorted(unknown)} (roles: {", ".join(ROLES)})')
    topics = {**ROLES, **(remaps or {})}
    if len(set(topics.values())) != len(topics):
        raise ValueError(f'two stream roles read one topic: {topics}')
    fixed = sorted(set(topics.values()) & {F_STATE, F_STATUS})
    if fixed:
        raise ValueError(f'{fixed[0]} is not a stream role\'s topic (the analysis reads it as it is)')
    return topics


def _setter(attr: str, i: int) -> Any:
    def set_(m: Any, v: float) -> None:
        getattr(m, attr)[i] = v
    return set_


def _vec(name: str, attr: str, i: int) -> fastbag.Column:
    return fastbag.Column(name, lambda m: getattr(m, attr)[i], _setter(attr, i))


def _set_stamped_z(m: Any, v: float) -> None:
    m.wrench.force.z = v


def _set_z(m: Any, v: float) -> None:
    m.force.z = v


def _set_data(m: Any, v: float) -> None:
    m.data = v


@dataclass(frozen=True)
class Reading:
    """How a stream's value (and its rate, where the type has one) is read from one message type."""

    type: str
    field: str
    """The field read, for messages: 'wrench.force.z', 'position[0]' ..."""
    value: fastbag.Column
    rate: fastbag.Column | None = None
    stamped: bool = True
    """The header's stamp; ``False`` (no header): the bag's log time, when the recorder received it."""


_R_STAMPED_Z = Reading(T_WRENCH_STAMPED, 'wrench.force.z',
                       fastbag.Column('value', lambda m: m.wrench.force.z, _set_stamped_z))
_R_Z = Reading(T_WRENCH, 'force.z', fastbag.Column('value', lambda m: m.force.z, _set_z), stamped=False)
_R_DATA = Reading(T_FLOAT64, 'data', fastbag.Column('value', lambda m: m.data, _set_data), stamped=False)
_R_JOINT = Reading(T_JOINT_STATE, 'position[0]', _vec('value', 'position', 0))
_R_JOINT_RATE = Reading(T_JOINT_STATE, 'position[0]', _vec('value', 'position', 0), _vec('rate', 'velocity', 0))

ACCEPTED: dict[str, dict[str, Reading]] = {
    'force': {r.type: r for r in (_R_STAMPED_Z, _R_Z, _R_DATA, _R_JOINT)},
    'desired': {r.type: r for r in (_R_JOINT_RATE, _R_STAMPED_Z, _R_Z, _R_DATA)},
    'position': {r.type: r for r in (_R_JOINT_RATE, _R_DATA)},
    'command': {r.type: r for r in (_R_JOINT, _R_DATA)},
}
"""Role -> the message types its stream is read from (the graph's own type first), and how.

The rate (``desired_rate``, ``velocity``) is read from a JointState's ``velocity[0]``; the
other types have none (an empty stream). A type without a header is stamped with the bag's
log time (:attr:`RunData.notes` says so)."""

_STATE_SPEC = fastbag.TopicSpec(F_STATE, itf.CONTROLLER_STATE.type,
                                [_vec(c, 'position', i) for i, c in enumerate(itf.STEP_CHANNELS)],
                                names_of=lambda m: list(m.name))
_FIXED_TYPES = {F_STATE: itf.CONTROLLER_STATE.type, F_STATUS: itf.TRAJECTORY_STATUS.type}


def _specs(topics: Mapping[str, str]) -> tuple[fastbag.TopicSpec, ...]:
    """The fast reader's specs: every accepted type of every role's topic, and the controller state."""
    return (*(fastbag.TopicSpec(topics[role], r.type, [r.value, *([r.rate] if r.rate else [])], stamped=r.stamped)
              for role in ROLES for r in ACCEPTED[role].values()), _STATE_SPEC)


def _type_error(path: Path, topic: str, msgtype: str, topics: Mapping[str, str]) -> BagReadError:
    """One line for a topic whose type the analysis cannot read, naming what it accepts there."""
    role = next((r for r, t in topics.items() if t == topic), None)
    if role is None:
        return BagReadError(f'{path}: topic {topic} has type {msgtype}; this graph publishes '
                            f'{_FIXED_TYPES[topic]} there')
    accepted = list(ACCEPTED[role])
    what = (f'this graph publishes {accepted[0]} there; the {role} is also read from ' if topic == ROLES[role]
            else f'the {role} is read from ')
    rest = accepted[1:] if topic == ROLES[role] else accepted
    return BagReadError(f'{path}: topic {topic} has type {msgtype}; {what}{", ".join(rest)}')


def find_bags(path: str | Path) -> list[Path]:
    """``path`` itself if it is a bag (has metadata.yaml or is an .mcap file), else the bags below it."""
    path = Path(path)
    if not path.exists():
        raise BagReadError(f'{path}: no such file or folder')
    if path.is_file() or (path / 'metadata.yaml').is_file():
        return [path]
    bags = sorted(p.parent for p in path.rglob('metadata.yaml'))
    if not bags:
        raise BagReadError(f'{path}: not a rosbag2 bag and no bag below it (no metadata.yaml)')
    return bags


def read_run(path: str | Path, fast: bool = True, topics: Mapping[str, str] | None = None) -> RunData:
    """Read one bag (a rosbag2 folder, or a bare .mcap file).

    Args:
        path: the bag.
        fast: use the columnar MCAP path where it applies (``False``: always rosbags).
        topics: role -> topic remaps (:data:`ROLES`, :func:`parse_topic_remaps`) for a bag
            recorded under other names; unnamed roles keep the graph's topics.

    Raises:
        BagReadError: missing, empty, truncated, not a bag, or an unknown message type.
    """
    path = Path(path)
    try:
        names = _topics(topics)
    except ValueError as exc:
        raise BagReadError(f'{path}: {exc}') from None
    if path.is_dir() and not (path / 'metadata.yaml').is_file():
        raise BagReadError(f'{path}: not a rosbag2 bag (no metadata.yaml)')
    if path.is_file() and path.stat().st_size == 0:
        raise BagReadError(f'{path}: empty file')
    run: RunData | None = None
    if fast:
        from mcap.exceptions import McapError

        try:
            run = _read_fast(path, names)
        except (fastbag.NotIndexedError, McapError, struct.error, EOFError):
            pass                                   # damaged or unindexed: rosbags reads it, or says what is wrong
        except fastbag.WrongTypeError as exc:
            raise _type_error(path, exc.topic, exc.msgtype, names) from None
        except (OSError, ValueError, KeyError, IndexError) as exc:
            raise BagReadError(f'{path}: cannot read the bag ({_first_line(exc)})') from None
    if run is None:
        run = _read_rosbags(path, names)
    run.topics = dict(names)
    run.notes = _reading_notes(run)
    return run


def _reading_notes(run: RunData) -> list[str]:
    """One line per stream whose type is not the graph's: what was read and how it was stamped."""
    notes = []
    for role in (r for r in ROLES if r in run.types):              # in role order, whichever reader
        msgtype = run.types[role]
        r = ACCEPTED[role][msgtype]
        if r is next(iter(ACCEPTED[role].values())):
            continue                                       # the graph's own type
        how = 'its header stamp' if r.stamped else 'the bag\'s log time (the type has no header)'
        notes.append(f'{role} from {run.topics[role]} ({msgtype}): {r.field}, stamped with {how}')
    return notes


def require_streams(run: RunData) -> None:
    """Raise :class:`BagReadError` (one line listing the topics the bag has) when it holds none of the roles' topics."""
    if any(t in run.counts for t in run.topics.values()):
        return
    wanted = ', '.join(f'{role} {topic}' for role, topic in run.topics.items())
    has = ', '.join(sorted(run.counts)) or 'no topic at all'
    raise BagReadError(f'{run.path}: none of the topics read ({wanted}); the bag has: {has} '
                       '(name them with --topic ROLE=/TOPIC)')


def _first_line(exc: BaseException) -> str:
    return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__


def _metadata(path: Path) -> dict[str, Any]:
    import yaml

    meta = path / 'metadata.yaml'
    if not meta.is_file():
        return {}
    return yaml.safe_load(meta.read_text()).get('rosbag2_bagfile_information', {}) or {}


def _mcap_files(path: Path) -> tuple[list[Path], dict[str, str]]:
    """The MCAP files of a bag and its custom_data; NotIndexedError if it is not an MCAP bag."""
    if path.is_file():
        if path.suffix != '.mcap':
            raise fastbag.NotIndexedError('not an .mcap file')
        return [path], _embedded_custom_data(path)
    info = _metadata(path)
    if info.get('storage_identifier') != 'mcap':
        raise fastbag.NotIndexedError('not MCAP storage')
    files = [path / f for f in info.get('relative_file_paths') or []]
    if not files or not all(f.is_file() for f in files):
        raise fastbag.NotIndexedError('a file listed in metadata.yaml is missing')
    return files, dict(info.get('custom_data') or {})


def _embedded_custom_data(path: Path) -> dict[str, str]:
    """custom_data of a bare .mcap file: rosbag2 stores its metadata.yaml in a 'rosbag2' metadata record."""
    import yaml
    from mcap.reader import make_reader

    with path.open('rb') as fh:
        for rec in make_reader(fh).iter_metadata():
            if rec.name == 'rosbag2' and 'serialized_metadata' in rec.metadata:
                info = yaml.safe_load(rec.metadata['serialized_metadata']) or {}
                return dict((info.get('rosbag2_bagfile_information') or info).get('custom_data') or {})
    return {}


def _apply_custom(run: RunData, custom: Mapping[str, str]) -> None:
    if 'run' in custom:
        run.meta = json.loads(custom['run'])
    run.received = {k.split('.', 1)[1]: int(v) for k, v in custom.items() if k.startswith('received.')}


def _read_fast(path: Path, topics: Mapping[str, str]) -> RunData:
    from rosbags.typesys import Stores, get_typestore

    files, custom = _mcap_files(path)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    run = RunData(path, reader='fast')
    _apply_custom(run, custom)
    specs = _specs(topics)
    wanted = (*dict.fromkeys(s.topic for s in specs), F_STATUS)
    merged: dict[str, list[fastbag.TopicData]] = {t: [] for t in wanted}
    read_type: dict[str, str] = {}
    for f in files:
        data, counts = fastbag.read_columns(f, specs, typestore)
        for topic, n in counts.items():
            run.counts[topic] = run.counts.get(topic, 0) + n
        for topic, d in data.items():
            if d.type and read_type.setdefault(topic, d.type) != d.type:
                raise ValueError(f'topic {topic} holds two types, {read_type[topic]} and {d.type}')
            merged[topic].append(d)
    run.status = _read_status(files, typestore)
    run.missing = sorted(set(wanted) - set(run.counts))

    def cat(topic: str, col: str) -> tuple[np.ndarray, np.ndarray]:
        parts = merged[topic]
        return (np.concatenate([p.stamp_array() for p in parts]) if parts else np.zeros(0, dtype=np.int64),
                np.concatenate([p.column(col) for p in parts]) if parts else np.zeros(0))

    streams: dict[str, tuple[Series, Series]] = {}
    for role, topic in topics.items():
        reading = ACCEPTED[role].get(read_type.get(topic, ''))
        if reading is None:
            streams[role] = (Series(), Series())
            continue
        run.types[role] = reading.type
        stamps, values = cat(topic, 'value')
        streams[role] = (Series(stamps, values), Series(stamps, cat(topic, 'rate')[1]) if reading.rate else Series())
    (run.force, _), (run.desired, run.desired_rate) = streams['force'], streams['desired']
    (run.position, run.velocity), (run.command, _) = streams['position'], streams['command']
    stamps, _ = cat(F_STATE, itf.STEP_CHANNELS[0])
    if stamps.size:
        # The step's channels (a bag from before 2026-12-23 has no others); its inputs are the bag's own streams.
        names = next((p.names for p in merged[F_STATE] if p.names), list(itf.STEP_CHANNELS))
        run.state_stamps = stamps
        run.state = {name: cat(F_STATE, col)[1] for name, col in zip(names, itf.STEP_CHANNELS, strict=False)}
    return run


def _read_status(files: list[Path], typestore: Any) -> list[str]:
    """The trajectory_server's status strings (a handful of messages) with the mcap library."""
    from mcap.reader import make_reader

    out: list[str] = []
    for f in files:
        with f.open('rb') as fh:
            for _, _, message in make_reader(fh).iter_messages(topics=[F_STATUS]):
                out.append(typestore.deserialize_cdr(message.data, 'std_msgs/msg/String').data)
    return out


def _read_rosbags(path: Path, topics: Mapping[str, str]) -> RunData:
    """Full deserialisation with rosbags AnyReader (any storage; the error messages)."""
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.rosbag2 import ReaderError
    from rosbags.typesys import Stores, get_typestore

    run = RunData(path, reader='rosbags')
    role_of = {topic: role for role, topic in topics.items()}
    wanted = (*topics.values(), F_STATE, F_STATUS)
    cols: dict[str, tuple[list[int], list[float], list[float]]] = {r: ([], [], []) for r in ROLES}
    reading_of: dict[str, Reading] = {}
    state_rows: list[list[float]] = []
    state_stamps: list[int] = []
    channels: list[str] = []
    try:
        with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            custom = getattr(reader, 'custom_data', None) or _metadata(path).get('custom_data') or {}
            _apply_custom(run, custom)
            conns = [c for c in reader.connections if c.topic in wanted]
            for c in conns:
                msgtype = fastbag.normalise_type(c.msgtype)
                role = role_of.get(c.topic)
                reading = ACCEPTED[role].get(msgtype) if role else None
                if (reading is None and role) or (not role and msgtype != _FIXED_TYPES[c.topic]):
                    raise _type_error(path, c.topic, msgtype, topics)
                if reading is not None:
                    if reading_of.setdefault(role, reading) is not reading:
                        raise ValueError(f'topic {c.topic} holds two types, {reading_of[role].type} and {msgtype}')
                    run.types[role] = reading.type
            run.missing = sorted(set(wanted) - {c.topic for c in conns})
            for conn in reader.connections:                   # every topic, read or not
                run.counts[conn.topic] = run.counts.get(conn.topic, 0) + conn.msgcount
            # (rosbags reads every connection when given none: a bag without our topics reads nothing)
            for conn, log_ns, raw in (reader.messages(connections=conns) if conns else ()):
                msg = reader.deserialize(raw, conn.msgtype)
                topic = conn.topic
                if topic == F_STATUS:
                    run.status.append(msg.data)
                    continue
                if topic == F_STATE:     # the step's channels, as the fast path reads them (its inputs are the
                    # bag's own streams; a bag from before 2026-12-23 has no others)
                    channels = list(msg.name[:N_STEP])
                    state_stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
                    state_rows.append(list(msg.position[:N_STEP]))
                    continue
                role = role_of[topic]
                reading = reading_of[role]
                s, v, r = cols[role]
                s.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec if reading.stamped
                         else int(log_ns))
                v.append(float(reading.value.get(msg)))
                if reading.rate is not None:
                    try:
                        r.append(float(reading.rate.get(msg)))
                    except IndexError:                   # an empty velocity array
                        r.append(np.nan)
    except BagReadError:
        raise
    except (AnyReaderError, ReaderError, OSError, ValueError, KeyError, Exception) as exc:  # noqa: B014
        # rosbags raises several kinds for damaged files (struct errors on a truncated chunk ...):
        # all of them end as one line naming the file, never a traceback.
        raise BagReadError(f'{path}: cannot read the bag ({_first_line(exc)})') from None

    def streams(role: str) -> tuple[Series, Series]:
        s, v, r = cols[role]
        reading = reading_of.get(role)
        return Series(s, v), (Series(s, r) if reading is not None and reading.rate is not None else Series())

    (run.force, _), (run.desired, run.desired_rate) = streams('force'), streams('desired')
    (run.position, run.velocity), (run.command, _) = streams('position'), streams('command')
    if state_rows:
        arr = np.array(state_rows, dtype=float)
        run.state = {name: arr[:, i] for i, name in enumerate(channels)}
        run.state_stamps = np.array(state_stamps, dtype=np.int64)
    return run
