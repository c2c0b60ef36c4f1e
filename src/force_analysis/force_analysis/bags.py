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

    @property
    def start_ns(self) -> int:
        """The profile's t = 0 as the trajectory_server announced it (0 if it never did)."""
        for s in self.status:
            if s.startswith('running') and ' @ ' in s:
                return int(s.rsplit(' @ ', 1)[1])
        return 0


F_WRENCH, F_DESIRED, F_JOINTS, F_COMMAND = (t.recorded for t in (itf.WRENCH, itf.DESIRED, itf.JOINT_STATES,
                                                                   itf.COMMAND))
F_STATE, F_STATUS = itf.CONTROLLER_STATE.recorded, itf.TRAJECTORY_STATUS.recorded
WANTED = (F_WRENCH, F_DESIRED, F_JOINTS, F_COMMAND, F_STATE, F_STATUS)

ROLES: dict[str, str] = {'force': F_WRENCH, 'desired': F_DESIRED, 'position': F_JOINTS, 'command': F_COMMAND}
"""The streams the analysis reads, by role, and the graph's own topic for each (``--topic ROLE=/NAME`` remaps them)."""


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
    return topics


def _setter(attr: str, i: int) -> Any:
    def set_(m: Any, v: float) -> None:
        getattr(m, attr)[i] = v
    return set_


def _vec(name: str, attr: str, i: int) -> fastbag.Column:
    return fastbag.Column(name, lambda m: getattr(m, attr)[i], _setter(attr, i))


def _force_z(m: Any, v: float) -> None:
    m.wrench.force.z = v


def _specs(topics: Mapping[str, str]) -> tuple[fastbag.TopicSpec, ...]:
    return (
        fastbag.TopicSpec(topics['force'], itf.WRENCH.type,
                          [fastbag.Column('value', lambda m: m.wrench.force.z, _force_z)]),
        fastbag.TopicSpec(topics['desired'], itf.DESIRED.type,
                          [_vec('value', 'position', 0), _vec('rate', 'velocity', 0)]),
        fastbag.TopicSpec(topics['position'], itf.JOINT_STATES.type,
                          [_vec('value', 'position', 0), _vec('rate', 'velocity', 0)]),
        fastbag.TopicSpec(topics['command'], itf.COMMAND.type, [_vec('value', 'position', 0)]),
        fastbag.TopicSpec(F_STATE, itf.CONTROLLER_STATE.type,
                          [_vec(c, 'position', i) for i, c in enumerate(itf.STATE_CHANNELS)],
                          names_of=lambda m: list(m.name)),
    )


SPECS = _specs(ROLES)
_TYPES = {s.topic: s.type for s in SPECS} | {F_STATUS: itf.TRAJECTORY_STATUS.type}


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
    if fast:
        from mcap.exceptions import McapError

        try:
            return _read_fast(path, names)
        except (fastbag.NotIndexedError, McapError, struct.error, EOFError):
            pass                                   # damaged or unindexed: rosbags reads it, or says what is wrong
        except (OSError, ValueError, KeyError, IndexError) as exc:
            raise BagReadError(f'{path}: cannot read the bag ({_first_line(exc)})') from None
    return _read_rosbags(path, names)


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
    wanted = (*(s.topic for s in specs), F_STATUS)
    merged: dict[str, list[fastbag.TopicData]] = {s.topic: [] for s in specs}
    for f in files:
        data, counts = fastbag.read_columns(f, specs, typestore)
        for topic, n in counts.items():
            run.counts[topic] = run.counts.get(topic, 0) + n
        for topic, d in data.items():
            merged[topic].append(d)
    run.status = _read_status(files, typestore)
    run.missing = sorted(set(wanted) - set(run.counts))

    def cat(topic: str, col: str) -> tuple[np.ndarray, np.ndarray]:
        parts = merged[topic]
        return (np.concatenate([p.stamp_array() for p in parts]) if parts else np.zeros(0, dtype=np.int64),
                np.concatenate([p.column(col) for p in parts]) if parts else np.zeros(0))

    run.force = Series(*cat(topics['force'], 'value'))
    run.desired = Series(*cat(topics['desired'], 'value'))
    run.desired_rate = Series(*cat(topics['desired'], 'rate'))
    run.position, run.velocity = Series(*cat(topics['position'], 'value')), Series(*cat(topics['position'], 'rate'))
    run.command = Series(*cat(topics['command'], 'value'))
    stamps, _ = cat(F_STATE, itf.STATE_CHANNELS[0])
    if stamps.size:
        names = next((p.names for p in merged[F_STATE] if p.names), list(itf.STATE_CHANNELS))
        run.state_stamps = stamps
        run.state = {name: cat(F_STATE, col)[1] for name, col in zip(names, itf.STATE_CHANNELS, strict=False)}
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
    types = {topics[r]: _TYPES[ROLES[r]] for r in ROLES} | {F_STATE: _TYPES[F_STATE], F_STATUS: _TYPES[F_STATUS]}
    wanted = tuple(types)
    cols: dict[str, tuple[list[int], list[float], list[float]]] = {r: ([], [], []) for r in ROLES}
    state_rows: list[list[float]] = []
    state_stamps: list[int] = []
    channels: list[str] = []
    try:
        with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            custom = getattr(reader, 'custom_data', None) or _metadata(path).get('custom_data') or {}
            _apply_custom(run, custom)
            conns = [c for c in reader.connections if c.topic in wanted]
            for c in conns:
                if c.msgtype != types[c.topic]:
                    raise ValueError(f'topic {c.topic} has type {c.msgtype}; this graph publishes '
                                     f'{types[c.topic]} there')
            run.missing = sorted(set(wanted) - {c.topic for c in conns})
            for conn in reader.connections:                   # every topic, read or not
                run.counts[conn.topic] = run.counts.get(conn.topic, 0) + conn.msgcount
            # (rosbags reads every connection when given none: a bag without our topics reads nothing)
            for conn, _, raw in (reader.messages(connections=conns) if conns else ()):
                msg = reader.deserialize(raw, conn.msgtype)
                topic = conn.topic
                if topic == F_STATUS:
                    run.status.append(msg.data)
                    continue
                ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                if topic == F_STATE:
                    channels = list(msg.name)
                    state_stamps.append(ns)
                    state_rows.append(list(msg.position))
                    continue
                role = role_of[topic]
                s, v, r = cols[role]
                s.append(ns)
                if role == 'force':
                    v.append(float(msg.wrench.force.z))
                else:
                    v.append(float(msg.position[0]))
                    r.append(float(msg.velocity[0]) if len(msg.velocity) else np.nan)
    except (AnyReaderError, ReaderError, OSError, ValueError, KeyError, Exception) as exc:  # noqa: B014
        # rosbags raises several kinds for damaged files (struct errors on a truncated chunk ...):
        # all of them end as one line naming the file, never a traceback.
        raise BagReadError(f'{path}: cannot read the bag ({_first_line(exc)})') from None
    run.force = Series(*cols['force'][:2])
    run.desired, run.desired_rate = Series(*cols['desired'][:2]), Series(cols['desired'][0], cols['desired'][2])
    run.position, run.velocity = Series(*cols['position'][:2]), Series(cols['position'][0], cols['position'][2])
    run.command = Series(*cols['command'][:2])
    if state_rows:
        arr = np.array(state_rows, dtype=float)
        run.state = {name: arr[:, i] for i, name in enumerate(channels)}
        run.state_stamps = np.array(state_stamps, dtype=np.int64)
    return run
