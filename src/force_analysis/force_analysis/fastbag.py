"""Fast columnar reading of indexed MCAP files: a few numbers per message, decoded with numpy.

Reading a 10-minute run of this graph (six 1 kHz topics, 3.6 million messages)
message by message with a full deserialiser takes minutes in Python. The
analysis needs only a stamp and one to twelve float64 fields of each message,
and within one topic of one run every message has the same CDR layout (the
frame id and the channel names do not change). So, per MCAP chunk:

1. the ``mcap`` library gives the summary: channels, schemas and the chunk
   index with each chunk's message-index offsets;
2. the chunk is read and decompressed (zstd or lz4, as the chunk says) and the
   per-channel message index (log time, offset of each message record) is
   read as one numpy array;
3. for a channel whose records all have the template's length, the wanted
   fields are gathered from all its records at once with fancy indexing.

The byte offsets of the fields are not hand-coded: they are found by
deserialising the channel's first message with ``rosbags``, changing one
field, serialising it again and seeing which 8 bytes moved (:func:`field_offset`).
A chunk whose records of a channel do not all share the template's length is
decoded message by message with ``rosbags`` instead, so a layout that varies
is read correctly, only slower.

A type without a header (``geometry_msgs/Wrench``, ``std_msgs/Float64`` from another
tool) is stamped with each message's log time, which the message index holds
beside the record's offset (:attr:`TopicSpec.stamped`).

Memory: one chunk (about 1 MiB with the rosbags writer, or whatever the
recorder flushed) plus the output columns; the file is never held whole.

Raises :class:`NotIndexedError` when a file has no usable summary (truncated,
unindexed): the caller then falls back to ``rosbags``' reader, which also
gives the one-line errors.
"""

from __future__ import annotations

import copy
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

MESSAGE_HEADER = 1 + 8 + 2 + 4 + 8 + 8
"""Bytes of an MCAP message record before its data: opcode, length, channel, sequence, log and publish time."""
_SENTINEL = -1.234567890123e-277


class NotIndexedError(RuntimeError):
    """The file has no summary or chunk index this reader can use."""


class WrongTypeError(ValueError):
    """A wanted topic holds a message type none of its specs reads; the caller words the message."""

    def __init__(self, topic: str, msgtype: str, accepted: Sequence[str]) -> None:
        super().__init__(f'topic {topic} has type {msgtype}; read from {", ".join(accepted)}')
        self.topic, self.msgtype, self.accepted = topic, msgtype, list(accepted)


def normalise_type(name: str) -> str:
    """'pkg/msg/Type' for a schema name, also when a writer left out the ``msg`` ('geometry_msgs/Wrench')."""
    parts = name.split('/')
    return f'{parts[0]}/msg/{parts[1]}' if len(parts) == 2 else name


@dataclass
class Column:
    """A field to decode: a name and how to reach it on a deserialised message."""

    name: str
    get: Callable[[Any], float]
    set: Callable[[Any, float], None]


@dataclass
class TopicSpec:
    """What to decode from one topic of one message type: a stamp and some float64 fields.

    Several specs may name one topic with different types (a stream that may come as a
    WrenchStamped or a Float64): the channel's type picks the spec; a type no spec names is an error.
    """

    topic: str
    type: str
    """The message type this spec reads ('pkg/msg/Type')."""
    columns: Sequence[Column]
    names_of: Callable[[Any], list[str]] | None = None
    """For a named vector (JointState as this graph uses it): the channel names, read from the first message."""
    stamped: bool = True
    """The stamp is the header's; ``False`` (a type without a header): the message's log time in the file."""


@dataclass
class TopicData:
    """The decoded columns of one topic, in message order."""

    stamps: list[np.ndarray] = field(default_factory=list)
    columns: dict[str, list[np.ndarray]] = field(default_factory=dict)
    names: list[str] = field(default_factory=list)
    count: int = 0
    type: str = ''
    """The message type read ('' if the file has no channel on the topic)."""

    def stamp_array(self) -> np.ndarray:
        return np.concatenate(self.stamps) if self.stamps else np.zeros(0, dtype=np.int64)

    def column(self, name: str) -> np.ndarray:
        parts = self.columns.get(name, [])
        return np.concatenate(parts) if parts else np.zeros(0, dtype=float)


def field_offset(raw: bytes, msgtype: str, typestore: Any, column: Column) -> int:
    """Offset in ``raw`` (the CDR bytes, encapsulation header included) of a float64 field.

    Found with rosbags: deserialise, set the field to a sentinel, serialise, and
    compare; the field is the 8 bytes that changed.

    Raises:
        ValueError: the field is not one float64 at a fixed place (then the fast path does not apply).
    """
    msg = typestore.deserialize_cdr(raw, msgtype)
    changed = copy.deepcopy(msg)
    column.set(changed, _SENTINEL)
    out = bytes(typestore.serialize_cdr(changed, msgtype))
    if len(out) != len(raw):
        raise ValueError(f'{msgtype}.{column.name}: serialised length changed')
    diff = [i for i in range(len(raw)) if raw[i] != out[i]]
    if not diff:
        raise ValueError(f'{msgtype}.{column.name}: no byte changed')
    lo = diff[0]
    if diff[-1] - lo >= 8 or struct.unpack_from('<d', out, lo)[0] != _SENTINEL:
        # the sentinel can share leading bytes with the value: align on the 8-byte slot that holds it
        lo = next((o for o in range(max(0, diff[-1] - 7), diff[0] + 1)
                   if struct.unpack_from('<d', out, o)[0] == _SENTINEL), -1)
        if lo < 0:
            raise ValueError(f'{msgtype}.{column.name}: not a little-endian float64 at a fixed offset')
    if raw[:2] != b'\x00\x01':
        raise ValueError(f'{msgtype}: not little-endian CDR')
    return lo


def _gather(buf: np.ndarray, starts: np.ndarray, width: int) -> np.ndarray:
    """Bytes ``[start, start + width)`` for every start, as an (N, width) uint8 array."""
    return buf[starts[:, None] + np.arange(width)]


class _Layout:
    """Where a topic's stamp and fields are in its CDR bytes (from the first message)."""

    def __init__(self, raw: bytes, msgtype: str, spec: TopicSpec, typestore: Any) -> None:
        self.length = len(raw)
        msg = typestore.deserialize_cdr(raw, msgtype)
        if spec.stamped:
            sec, nsec = struct.unpack_from('<iI', raw, 4)
            if (sec, nsec) != (msg.header.stamp.sec, msg.header.stamp.nanosec):
                raise ValueError(f'{msgtype}: the header stamp is not at the start')
        self.offsets: dict[str, int | None] = {}
        for c in spec.columns:
            try:
                self.offsets[c.name] = field_offset(raw, msgtype, typestore, c)
            except IndexError:
                self.offsets[c.name] = None     # not in this message (an empty velocity array): NaN
        self.names = spec.names_of(msg) if spec.names_of else []


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        import lz4.frame

        return lz4.frame.decompress(data)
    raise NotIndexedError(f'unknown chunk compression {compression!r}')


def read_columns(path: Path, specs: Sequence[TopicSpec], typestore: Any) -> tuple[dict[str, TopicData], dict[str, int]]:
    """Decode ``specs`` from one MCAP file; returns (data per topic, message count per topic of the whole file).

    Schema names are compared after :func:`normalise_type`.

    Raises:
        NotIndexedError: no summary, no chunk index, or no statistics.
        WrongTypeError: a wanted topic holds a type no spec of it reads.
        ValueError: a wanted topic holds two types.
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    by_key = {(s.topic, s.type): s for s in specs}
    accepted: dict[str, list[str]] = {}
    for s in specs:
        accepted.setdefault(s.topic, []).append(s.type)
    out = {t: TopicData() for t in accepted}
    with path.open('rb') as fh:
        try:
            summary = make_reader(fh).get_summary()
        except (McapError, ValueError, struct.error, EOFError) as exc:
            raise NotIndexedError(f'no usable summary ({exc})') from None
        if summary is None or not summary.chunk_indexes or summary.statistics is None:
            raise NotIndexedError('no summary or chunk index')
        if any(c.message_encoding != 'cdr' for c in summary.channels.values()):
            raise NotIndexedError('a channel is not CDR')
        counts: dict[str, int] = {ch.topic: 0 for ch in summary.channels.values()}
        for cid, n in summary.statistics.channel_message_counts.items():
            topic = summary.channels[cid].topic
            counts[topic] += n
        wanted = {cid: ch for cid, ch in summary.channels.items() if ch.topic in accepted}
        msgtype = {cid: normalise_type(summary.schemas[ch.schema_id].name) for cid, ch in wanted.items()}
        spec_of: dict[int, TopicSpec] = {}
        for cid, ch in wanted.items():
            spec = by_key.get((ch.topic, msgtype[cid]))
            if spec is None:
                raise WrongTypeError(ch.topic, msgtype[cid], accepted[ch.topic])
            dest = out[ch.topic]
            if dest.type and dest.type != spec.type:
                raise ValueError(f'topic {ch.topic} holds two types, {dest.type} and {spec.type}')
            dest.type = spec.type
            dest.columns = dest.columns or {c.name: [] for c in spec.columns}
            spec_of[cid] = spec
        layouts: dict[int, _Layout | None] = {}
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            present = [cid for cid in ci.message_index_offsets if cid in wanted]
            if not present:
                continue
            fh.seek(ci.chunk_start_offset)
            rec = fh.read(ci.chunk_length)
            # Chunk record: opcode, length, start, end, uncompressed size, crc, compression, records length.
            (clen,) = struct.unpack_from('<I', rec, 1 + 8 + 8 + 8 + 8 + 4)
            comp_at = 1 + 8 + 8 + 8 + 8 + 4 + 4
            compression = rec[comp_at:comp_at + clen].decode()
            (rlen,) = struct.unpack_from('<Q', rec, comp_at + clen)
            data = _decompress(rec[comp_at + clen + 8:comp_at + clen + 8 + rlen], compression, ci.uncompressed_size)
            buf = np.frombuffer(data, dtype=np.uint8)
            fh.seek(ci.chunk_start_offset + ci.chunk_length)
            index = fh.read(ci.message_index_length)
            base = ci.chunk_start_offset + ci.chunk_length
            for cid in present:
                at = ci.message_index_offsets[cid] - base
                (n_bytes,) = struct.unpack_from('<I', index, at + 1 + 8 + 2)
                entries = np.frombuffer(index, dtype='<u8', count=n_bytes // 8, offset=at + 1 + 8 + 2 + 4)
                offsets = entries[1::2].astype(np.int64)
                if offsets.size == 0:
                    continue
                log_times = entries[0::2].astype(np.int64)
                spec = spec_of[cid]
                dest = out[spec.topic]
                if cid not in layouts:
                    first = int(offsets[0])
                    (length,) = struct.unpack_from('<Q', data, first + 1)
                    raw = bytes(data[first + MESSAGE_HEADER:first + 9 + length])
                    try:
                        layouts[cid] = _Layout(raw, msgtype[cid], spec, typestore)
                        dest.names = layouts[cid].names
                    except (ValueError, AttributeError, KeyError, TypeError):
                        layouts[cid] = None
                _decode(buf, data, offsets, log_times, layouts[cid], spec, msgtype[cid], typestore, dest)
    return out, counts


def _decode(buf: np.ndarray, data: bytes, offsets: np.ndarray, log_times: np.ndarray, layout: _Layout | None,
            spec: TopicSpec, msgtype: str, typestore: Any, dest: TopicData) -> None:
    """Append one chunk's messages of one channel to ``dest`` (``log_times``: the message index's, per message)."""
    lengths = _gather(buf, offsets + 1, 8).view('<u8')[:, 0].astype(np.int64) - (MESSAGE_HEADER - 9)
    if layout is not None and np.all(lengths == layout.length):
        start = offsets + MESSAGE_HEADER
        if spec.stamped:
            dest.stamps.append(_gather(buf, start + 4, 4).view('<i4')[:, 0].astype(np.int64) * 1_000_000_000
                               + _gather(buf, start + 8, 4).view('<u4')[:, 0])
        else:
            dest.stamps.append(log_times.copy())
        for c in spec.columns:
            at = layout.offsets[c.name]
            dest.columns[c.name].append(np.full(offsets.size, np.nan) if at is None else
                                        _gather(buf, start + at, 8).view('<f8')[:, 0].copy())
    else:                                      # layout varies (or unknown): decode each message
        stamps, cols = [], {c.name: [] for c in spec.columns}
        for off, n, log_ns in zip(offsets.tolist(), lengths.tolist(), log_times.tolist(), strict=True):
            msg = typestore.deserialize_cdr(bytes(data[off + MESSAGE_HEADER:off + MESSAGE_HEADER + n]), msgtype)
            stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec if spec.stamped
                          else log_ns)
            for c in spec.columns:
                try:
                    cols[c.name].append(float(c.get(msg)))
                except (IndexError, AttributeError):
                    cols[c.name].append(np.nan)
            if spec.names_of and not dest.names:
                dest.names = spec.names_of(msg)
        dest.stamps.append(np.array(stamps, dtype=np.int64))
        for c in spec.columns:
            dest.columns[c.name].append(np.array(cols[c.name], dtype=float))
    dest.count += int(offsets.size)
