"""Write rosbag2 bags with MCAP storage from raw CDR bytes (no rclpy here).

A thin layer over the ``rosbags`` writer, which writes the rosbag2 layout
(``metadata.yaml`` + ``<name>.mcap``) that ``ros2 bag info/play``, the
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
  1 MiB (about 2 s of this graph);
* optional splitting by file size or message time span, in rosbag2's layout for
  split bags: ``<name>_0.mcap``, ``<name>_1.mcap``, ... in the one bag folder and,
  at close, one ``metadata.yaml`` that lists every file (``relative_file_paths``,
  ``files`` with each file's start, duration and count) and the counts over all
  of them. The rosbags writer writes one file per bag, so each part is written by
  its own rosbags ``Writer`` in a sub-folder ``<name>_<k>/`` (the part being
  written) and its .mcap is moved up into the bag folder once that writer has
  closed it. A part in the bag folder is therefore always a complete MCAP file
  (summary, footer, its own copy of every schema and channel) and only the part
  in the sub-folder is open: after a SIGKILL, ``recover`` keeps the complete
  parts and rebuilds the open one. A finished part is closed, put on disk and
  moved up by a worker thread while the messages go on into the next part: the
  close costs 0.1-0.2 s of Python (the rosbags writer's YAML) plus an fsync, and
  done inline it stalled the recorder's executor at every split (with 0.01 s parts
  the recorder of a lockstep run kept 36 of 5000 samples, and a 0.5 s split once
  cost a CI run two samples). Two part sub-folders may therefore exist for a
  moment; ``recover`` handles any number.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import shutil
import time
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore

from ear_force_common.interfaces import QosSpec

DEFAULT_FLUSH_PERIOD_S = 0.1
"""How often the open MCAP chunk is closed and flushed: the most a SIGKILL can lose."""


METADATA_KEY = 'rosbag2_bagfile_information'
"""The top-level key of a rosbag2 ``metadata.yaml``."""


class BagError(RuntimeError):
    """A bag that cannot be written; the message names the path and the problem."""


def rosbags_qos(spec: QosSpec) -> Qos:
    """Our QoS entry as the rosbags Qos the bag's metadata records (the publisher's offered QoS)."""
    zero = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, spec.depth,
               QosReliability.RELIABLE if spec.reliability == 'reliable' else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if spec.durability == 'transient_local' else QosDurability.VOLATILE,
               zero, zero, QosLiveliness.AUTOMATIC, zero, False)


def part_file_name(bag: Path, index: int) -> str:
    """The name of a split bag's part ``index``, as rosbag2 names them: ``<bag name>_<index>.mcap``."""
    return f'{bag.name}_{index}.mcap'


def merge_metadata(parts: list[dict[str, Any]], custom_data: dict[str, str] | None) -> dict[str, Any]:
    """One rosbag2 metadata over several single-file ones (a split bag's parts, in order).

    Args:
        parts: each part's ``rosbag2_bagfile_information``, as the rosbags writer wrote it for that file alone.
        custom_data: the bag's custom_data (None or empty: none).

    Returns:
        The whole ``metadata.yaml`` content: every file in ``relative_file_paths`` and ``files``, per-topic
        counts summed over the parts (topics in order of first appearance), the bag's start and duration.
    """
    if not parts:
        raise ValueError('merge_metadata needs at least one part')
    first = parts[0]
    files = [entry for part in parts for entry in part['files']]
    spans = [(f['starting_time']['nanoseconds_since_epoch'], f['duration']['nanoseconds'])
             for f in files if f['message_count'] > 0]
    if spans:
        start = min(s for s, _ in spans)
        duration = max(s + d for s, d in spans) - start
    else:                                    # no message at all: what the rosbags writer writes for an empty bag
        start, duration = first['starting_time']['nanoseconds_since_epoch'], first['duration']['nanoseconds']
    topics: dict[str, dict[str, Any]] = {}
    for part in parts:
        for entry in part['topics_with_message_count']:
            name = entry['topic_metadata']['name']
            if name in topics:
                topics[name]['message_count'] += entry['message_count']
            else:
                topics[name] = {'topic_metadata': dict(entry['topic_metadata']),
                                'message_count': entry['message_count']}
    return {METADATA_KEY: {
        'version': first['version'],
        'storage_identifier': first['storage_identifier'],
        'relative_file_paths': [path for part in parts for path in part['relative_file_paths']],
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f['message_count'] for f in files),
        'topics_with_message_count': list(topics.values()),
        'compression_format': first['compression_format'],
        'compression_mode': first['compression_mode'],
        'files': files,
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': first['ros_distro'],
    }}


def write_metadata(bag: Path, metadata: dict[str, Any]) -> None:
    """Write ``bag/metadata.yaml`` atomically (a temporary file, then a rename), as the rosbags writer does."""
    tmp = bag / 'metadata.yaml.tmp'
    tmp.write_text(yaml.safe_dump(metadata, default_flow_style=False, sort_keys=False), 'utf8')
    tmp.replace(bag / 'metadata.yaml')


_YAML_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
"""libyaml's safe loader where PyYAML has it (a part's metadata in 5 ms instead of 40 ms), else the pure one."""


def _fsync(path: Path) -> None:
    """Put a finished file (or a folder's entries) on disk: a completed part survives a power loss too."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _check_split(path: Path, split_size_bytes: Any, split_duration_s: Any) -> None:
    if split_size_bytes is not None and (isinstance(split_size_bytes, bool)
                                         or not isinstance(split_size_bytes, numbers.Integral)
                                         or split_size_bytes <= 0):
        raise BagError(f'{path}: split_size_bytes = {split_size_bytes!r} must be a positive whole number of bytes '
                       '(None: no size limit)')
    if split_duration_s is not None and (isinstance(split_duration_s, bool)
                                         or not isinstance(split_duration_s, numbers.Real)
                                         or not math.isfinite(split_duration_s) or split_duration_s <= 0):
        raise BagError(f'{path}: split_duration_s = {split_duration_s!r} must be a positive finite number of seconds '
                       '(None: no duration limit)')


def _flush_writer(writer: Any) -> None:
    """Close a writer's open MCAP chunk and flush its file (the rosbags 0.11 storage's close_chunk)."""
    storage = getattr(writer, 'storage', None)
    close_chunk = getattr(storage, 'close_chunk', None)
    chunk = getattr(storage, 'chunk', None)
    if close_chunk is not None and chunk is not None and chunk.bio.tell():
        close_chunk()
    bio = getattr(storage, 'bio', None)
    if bio is not None:
        bio.flush()


class BagWriter:
    """One rosbag2 MCAP bag, opened on construction; use as a context manager or call :meth:`close`.

    Args:
        path: the bag folder to create (must not exist).
        compression: 'none' or 'zstd' (per MCAP chunk).
        flush_period_s: close the open chunk and flush at least this often while writing.
        run_metadata: written to ``run.json`` in the bag folder at once (for recovery)
            and to custom_data at close.
        split_size_bytes: start a new file before a message once the current one holds this
            many bytes (None: no size limit). A part ends up at most one message and its
            summary (a few kB: schemas, channels, indexes) larger.
        split_duration_s: start a new file before a message whose timestamp lies more than
            this after the current file's first (None: no duration limit). Both limits as
            rosbag2's ``max_bagfile_size`` / ``max_bagfile_duration``; with either one set the
            files are ``<name>_0.mcap``, ``<name>_1.mcap``, ...; with neither, ``<name>.mcap``.

    Raises:
        BagError: the folder exists already, a parameter is out of range, or the writer cannot open it.
    """

    def __init__(self, path: str | Path, compression: str = 'none', flush_period_s: float = DEFAULT_FLUSH_PERIOD_S,
                 run_metadata: dict[str, Any] | None = None, split_size_bytes: int | None = None,
                 split_duration_s: float | None = None) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path} exists already, not overwriting')
        if compression not in ('none', 'zstd'):
            raise BagError(f'{self.path}: compression = {compression!r} is unknown; allowed: none, zstd')
        _check_split(self.path, split_size_bytes, split_duration_s)
        self.compression = compression
        self.split_size_bytes = split_size_bytes
        self.split_duration_ns = None if split_duration_s is None else int(round(split_duration_s * 1e9))
        self.split = split_size_bytes is not None or split_duration_s is not None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.topics: dict[str, tuple[str, Qos]] = {}
        self.connections: dict[str, Any] = {}
        self.received: dict[str, int] = {}
        self.custom_data: dict[str, str] = {}
        self.parts: list[dict[str, Any]] = []
        """Metadata of the finished parts of a split bag (each as the rosbags writer wrote it for that file)."""
        self.part_files: list[Path] = []
        """The finished parts of a split bag, in order (filled by the finisher thread as each part is done)."""
        self._next_part = 0
        self._finisher: ThreadPoolExecutor | None = None
        self._finishing: list[Future[None]] = []
        if self.split:
            try:
                self.path.mkdir()
            except OSError as exc:
                raise BagError(f'{self.path}: cannot create the bag folder ({exc})') from None
            self.writer = self._open_part()
        else:
            self.writer = self._new_writer(self.path)
        if run_metadata:
            # Saved at once beside the MCAP file: a killed recorder never writes metadata.yaml.
            (self.path / 'run.json').write_text(json.dumps(run_metadata, sort_keys=True, default=str))
        self.flush_period_s = flush_period_s
        self._last_flush = time.monotonic()
        self.closed = False

    def _new_writer(self, folder: Path) -> Writer:
        writer = Writer(folder, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP)
        if self.compression == 'zstd':
            writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        try:
            writer.open()
        except WriterError as exc:
            raise BagError(f'{self.path}: {exc}') from None
        return writer

    def _open_part(self) -> Writer:
        """The next part's writer, in its sub-folder, with every topic declared so far (each file self-contained)."""
        writer = self._new_writer(self.path / Path(part_file_name(self.path, self._next_part)).stem)
        self._next_part += 1
        self.connections = {topic: writer.add_connection(topic, msgtype, typestore=self.typestore,
                                                         offered_qos_profiles=[offered])
                            for topic, (msgtype, offered) in self.topics.items()}
        self._part_messages = 0
        self._part_start_ns = 0
        return writer

    def _finish_part(self, writer: Writer) -> None:
        """Close a part (a complete MCAP file), put it on disk, move it into the bag folder, keep its metadata.

        Runs on the finisher thread (one, so the parts finish in order), or inline at :meth:`close`.
        """
        folder = writer.path
        writer.close()
        done = folder / f'{folder.name}.mcap'
        _fsync(done)
        info = yaml.load((folder / 'metadata.yaml').read_text(), Loader=_YAML_LOADER)[METADATA_KEY]
        target = self.path / done.name
        done.replace(target)
        _fsync(self.path)
        shutil.rmtree(folder)                 # only the part's metadata.yaml is left in it
        self.parts.append(info)
        self.part_files.append(target)

    def _check_finished(self) -> None:
        """Raise a finished part's failure (a full disk, say) here, in the writing thread; forget the done ones."""
        while self._finishing and self._finishing[0].done():
            self._finishing.pop(0).result()

    def _rollover(self) -> None:
        self._check_finished()
        old = self.writer
        _flush_writer(old)          # on disk before the hand-over: a crash while it finishes loses none of it
        self.writer = self._open_part()
        if self._finisher is None:
            self._finisher = ThreadPoolExecutor(max_workers=1, thread_name_prefix='bag_part_finisher')
        self._finishing.append(self._finisher.submit(self._finish_part, old))
        self._last_flush = time.monotonic()

    def _drain(self) -> None:
        """Wait for every part handed to the finisher (:meth:`wait_for_parts`), then stop the finisher."""
        try:
            self.wait_for_parts()
        finally:
            self._finishing = []
            if self._finisher is not None:
                self._finisher.shutdown(wait=True)
                self._finisher = None

    def add_topic(self, topic: str, msgtype: str, qos: QosSpec) -> None:
        """Declare a topic (name as recorded, e.g. '/force/wrench'; type 'pkg/msg/Type')."""
        if msgtype not in self.typestore.types:
            raise BagError(f'{self.path}: message type {msgtype} of {topic} is not in the Jazzy type store')
        offered = rosbags_qos(qos)
        self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.typestore,
                                                             offered_qos_profiles=[offered])
        self.topics[topic] = (msgtype, offered)
        self.received[topic] = 0

    def _part_size(self) -> int:
        """Bytes of the current part: what is in its file, the open chunk and the open chunk's message index."""
        storage = self.writer.storage
        chunk = storage.chunk
        return storage.bio.tell() + chunk.bio.tell() + 16 * sum(len(index) for index in chunk.msgs.values())

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized (CDR) message (into a new part first if the current one is full)."""
        if self.split:
            if self._part_messages and (
                    (self.split_size_bytes is not None and self._part_size() >= self.split_size_bytes)
                    or (self.split_duration_ns is not None
                        and timestamp_ns - self._part_start_ns > self.split_duration_ns)):
                self._rollover()
            if not self._part_messages or timestamp_ns < self._part_start_ns:
                self._part_start_ns = timestamp_ns
            self._part_messages += 1
        self.writer.write(self.connections[topic], timestamp_ns, data)
        self.received[topic] += 1
        now = time.monotonic()
        if now - self._last_flush >= self.flush_period_s:
            self.flush()
            self._last_flush = now

    def flush(self) -> None:
        """Put everything written so far into the file (closes the open MCAP chunk)."""
        _flush_writer(self.writer)

    def wait_for_parts(self) -> None:
        """Wait until every finished part is complete in the bag folder (the finisher thread has done them)."""
        for future in list(self._finishing):
            future.result()
        self._check_finished()

    def set_custom_data(self, key: str, value: str) -> None:
        """Store ``key: value`` in the bag's custom_data (written at close)."""
        self.custom_data[key] = str(value)

    def close(self, run_metadata: dict[str, Any] | None = None) -> None:
        """Store the metadata and counts and close the bag (metadata.yaml, MCAP summary). Idempotent."""
        if self.closed:
            return
        self.closed = True
        if run_metadata is not None:
            self.custom_data['run'] = json.dumps(run_metadata, sort_keys=True, default=str)
        for topic, count in self.received.items():
            self.custom_data[f'received.{topic}'] = str(count)
        for key, value in self.custom_data.items():
            self.writer.set_custom_data(key, value)
        if not self.split:
            self.writer.close()
            return
        try:
            self._drain()
        finally:
            self._finish_part(self.writer)
        write_metadata(self.path, merge_metadata(self.parts, self.custom_data))

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
