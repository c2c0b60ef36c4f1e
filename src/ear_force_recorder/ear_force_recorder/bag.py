"""Write rosbag2 bags with MCAP storage from raw CDR bytes (no rclpy here).

A thin layer over the ``rosbags`` writer, which writes the rosbag2 layout
(``metadata.yaml`` + ``<name>_0.mcap``) that ``ros2 bag info/play``, the
``rosbags`` reader and the ``mcap`` library all read. It adds what this project
needs on top:

* per-topic counts of what was received, stored in the bag's ``custom_data``
  (``received.<topic>``) beside rosbag2's own per-topic message counts, so a
  loss shows as a difference between what publishers sent and what the bag holds;
* the run's metadata (law and parameters, profile, plant, git commit, start
  time) as ``custom_data`` (``run``, JSON);
* a bounded loss window after a crash: every ``flush_period_s`` (0.1 s) the open
  MCAP chunk is closed and the file flushed, so a SIGKILL loses at most that much
  (plus the OS's unwritten pages). That uses the rosbags 0.11 MCAP writer's
  ``close_chunk`` (pinned in requirements.txt); without it, chunks close every
  1 MiB (about 2 s of this graph).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore

from ear_force_common.interfaces import QosSpec

DEFAULT_FLUSH_PERIOD_S = 0.1
"""How often the open MCAP chunk is closed and flushed: the most a SIGKILL can lose."""


class BagError(RuntimeError):
    """A bag that cannot be written; the message names the path and the problem."""


def rosbags_qos(spec: QosSpec) -> Qos:
    """Our QoS entry as the rosbags Qos the bag's metadata records (the publisher's offered QoS)."""
    zero = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, spec.depth,
               QosReliability.RELIABLE if spec.reliability == 'reliable' else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if spec.durability == 'transient_local' else QosDurability.VOLATILE,
               zero, zero, QosLiveliness.AUTOMATIC, zero, False)


class BagWriter:
    """One rosbag2 MCAP bag, opened on construction; use as a context manager or call :meth:`close`.

    Args:
        path: the bag folder to create (must not exist).
        compression: 'none' or 'zstd' (per MCAP chunk).
        flush_period_s: close the open chunk and flush at least this often while writing.
        run_metadata: written to ``run.json`` in the bag folder at once (for recovery)
            and to custom_data at close.

    Raises:
        BagError: the folder exists already, or the writer cannot open it.
    """

    def __init__(self, path: str | Path, compression: str = 'none', flush_period_s: float = DEFAULT_FLUSH_PERIOD_S,
                 run_metadata: dict[str, Any] | None = None) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path} exists already, not overwriting')
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.writer = Writer(self.path, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP)
        if compression == 'zstd':
            self.writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        elif compression != 'none':
            raise BagError(f'{self.path}: compression = {compression!r} is unknown; allowed: none, zstd')
        try:
            self.writer.open()
        except WriterError as exc:
            raise BagError(f'{self.path}: {exc}') from None
        if run_metadata:
            # Saved at once beside the MCAP file: a killed recorder never writes metadata.yaml.
            (self.path / 'run.json').write_text(json.dumps(run_metadata, sort_keys=True, default=str))
        self.connections: dict[str, Any] = {}
        self.received: dict[str, int] = {}
        self.flush_period_s = flush_period_s
        self._last_flush = time.monotonic()
        self.closed = False

    def add_topic(self, topic: str, msgtype: str, qos: QosSpec) -> None:
        """Declare a topic (name as recorded, e.g. '/force/wrench'; type 'pkg/msg/Type')."""
        if msgtype not in self.typestore.types:
            raise BagError(f'{self.path}: message type {msgtype} of {topic} is not in the Jazzy type store')
        self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.typestore,
                                                             offered_qos_profiles=[rosbags_qos(qos)])
        self.received[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized (CDR) message."""
        self.writer.write(self.connections[topic], timestamp_ns, data)
        self.received[topic] += 1
        now = time.monotonic()
        if now - self._last_flush >= self.flush_period_s:
            self.flush()
            self._last_flush = now

    def flush(self) -> None:
        """Put everything written so far into the file (closes the open MCAP chunk)."""
        storage = getattr(self.writer, 'storage', None)
        close_chunk = getattr(storage, 'close_chunk', None)
        chunk = getattr(storage, 'chunk', None)
        if close_chunk is not None and chunk is not None and chunk.bio.tell():
            close_chunk()
        bio = getattr(storage, 'bio', None)
        if bio is not None:
            bio.flush()

    def close(self, run_metadata: dict[str, Any] | None = None) -> None:
        """Store the metadata and counts and close the bag (metadata.yaml, MCAP summary). Idempotent."""
        if self.closed:
            return
        self.closed = True
        if run_metadata is not None:
            self.writer.set_custom_data('run', json.dumps(run_metadata, sort_keys=True, default=str))
        for topic, count in self.received.items():
            self.writer.set_custom_data(f'received.{topic}', str(count))
        self.writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
