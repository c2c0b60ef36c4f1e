"""Read this graph's rosbag2 bags (MCAP or SQLite) with ``rosbags``: no ROS installation needed.

:func:`read_run` returns the streams the analysis needs (force, desired force,
encoder, command, controller state) and the run metadata the recorder stored,
and raises :class:`BagReadError` with a one-line message naming the file and
the problem for anything that is not a readable bag of this graph.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ear_force_common import interfaces as itf


class BagReadError(RuntimeError):
    """A bag that cannot be read; the message names the path and the problem."""


@dataclass
class RunData:
    """What one bag holds, by stamp [ns]."""

    path: Path
    force: dict[int, float] = field(default_factory=dict)
    desired: dict[int, float] = field(default_factory=dict)
    position: dict[int, float] = field(default_factory=dict)
    command: dict[int, float] = field(default_factory=dict)
    state: dict[str, np.ndarray] = field(default_factory=dict)
    state_stamps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    status: list[str] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    received: dict[str, int] = field(default_factory=dict)
    missing: list[str] = field(default_factory=list)

    @property
    def start_ns(self) -> int:
        """The profile's t = 0 as the trajectory_server announced it (0 if it never did)."""
        for s in self.status:
            if s.startswith('running') and ' @ ' in s:
                return int(s.rsplit(' @ ', 1)[1])
        return 0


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


def read_run(path: str | Path) -> RunData:
    """Read one bag (a rosbag2 folder, or a bare .mcap file).

    Raises:
        BagReadError: missing, empty, truncated, not a bag, or an unknown message type.
    """
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.rosbag2 import ReaderError
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    if path.is_dir() and not (path / 'metadata.yaml').is_file():
        raise BagReadError(f'{path}: not a rosbag2 bag (no metadata.yaml)')
    if path.is_file() and path.stat().st_size == 0:
        raise BagReadError(f'{path}: empty file')
    run = RunData(path)
    wanted = {'/' + t.name.lstrip('/'): t for t in (itf.WRENCH, itf.DESIRED, itf.JOINT_STATES, itf.COMMAND,
                                                      itf.CONTROLLER_STATE, itf.TRAJECTORY_STATUS)}
    state_rows: list[list[float]] = []
    state_stamps: list[int] = []
    channels: list[str] = []
    try:
        with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            custom = getattr(reader, 'custom_data', None) or _custom_data(path)
            if 'run' in custom:
                run.meta = json.loads(custom['run'])
            run.received = {k.split('.', 1)[1]: int(v) for k, v in custom.items() if k.startswith('received.')}
            conns = [c for c in reader.connections if c.topic in wanted]
            run.missing = sorted(set(wanted) - {c.topic for c in conns})
            for conn in reader.connections:                   # every topic, read or not
                run.counts[conn.topic] = run.counts.get(conn.topic, 0) + conn.msgcount
            for conn, _, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                topic = conn.topic
                if topic == '/trajectory_server/status':
                    run.status.append(msg.data)
                    continue
                ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                if topic == '/force/wrench':
                    run.force[ns] = float(msg.wrench.force.z)
                elif topic == '/force/desired':
                    run.desired[ns] = float(msg.position[0])
                elif topic == '/stage/joint_states':
                    run.position[ns] = float(msg.position[0])
                elif topic == '/stage/command':
                    run.command[ns] = float(msg.position[0])
                else:
                    channels = list(msg.name)
                    state_stamps.append(ns)
                    state_rows.append(list(msg.position))
    except (AnyReaderError, ReaderError, OSError, ValueError, KeyError, Exception) as exc:  # noqa: B014
        # rosbags raises several kinds for damaged files (struct errors on a truncated chunk ...):
        # all of them end as one line naming the file, never a traceback.
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise BagReadError(f'{path}: cannot read the bag ({text})') from None
    if state_rows:
        arr = np.array(state_rows, dtype=float)
        run.state = {name: arr[:, i] for i, name in enumerate(channels)}
        run.state_stamps = np.array(state_stamps, dtype=np.int64)
    return run


def _custom_data(path: Path) -> dict[str, str]:
    """custom_data from metadata.yaml (older rosbags readers do not expose it)."""
    import yaml

    meta = path / 'metadata.yaml' if path.is_dir() else None
    if meta is None or not meta.is_file():
        return {}
    info = yaml.safe_load(meta.read_text()).get('rosbag2_bagfile_information', {})
    return dict(info.get('custom_data') or {})
