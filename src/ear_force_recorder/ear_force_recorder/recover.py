"""Recover a bag whose recorder was killed (SIGKILL, power loss): one command.

Usage::

    python -m ear_force_recorder.recover <bag folder or .mcap> [--out <new bag folder>]

A killed recorder leaves an MCAP file without its summary and footer, and no
``metadata.yaml``. This reads the file with the ``mcap`` library's stream reader
up to the first damaged record, keeps every schema, channel and message read
so far, and writes them into a new, complete bag (default ``<bag>_recovered``)
with the run metadata the recorder saved at start (``run.json`` beside the
MCAP file) and ``recovered.*`` notes in its custom_data. What can be lost is
what the recorder had not flushed yet: at most its ``flush_period_s`` (0.1 s by
default) plus the operating system's unwritten pages (none if only the process
died).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ear_force_common import interfaces as itf

from .bag import BagError, BagWriter

_QOS = {'/' + t.name.lstrip('/'): t.qos for t in itf.TOPICS}


def _mcap_file(path: Path) -> Path:
    if path.is_file():
        return path
    files = sorted(path.glob('*.mcap'))
    if not files:
        raise BagError(f'{path}: no .mcap file to recover')
    return files[0]


def recover(path: str | Path, out: str | Path | None = None) -> tuple[Path, dict[str, int], str]:
    """Recover ``path`` into ``out``; returns (new bag, messages per topic, why reading stopped)."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such file or folder')
    src = _mcap_file(path)
    bag_dir = src.parent if path.is_file() else path
    out = Path(out) if out else bag_dir.with_name(bag_dir.name + '_recovered')
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    stop = 'end of file'
    with src.open('rb') as fh:
        reader = StreamReader(fh, skip_magic=False, emit_chunks=False)
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
        except (McapError, EOFError, ValueError, OSError) as exc:   # the truncated tail
            stop = f'{type(exc).__name__} {exc}'.strip()
        except Exception as exc:  # noqa: BLE001 - any damaged record ends the readable part
            stop = f'{type(exc).__name__} {exc}'.strip()
    if not channels:
        raise BagError(f'{src}: nothing recoverable (no channel records before the damage: {stop})')
    run_json = bag_dir / 'run.json'
    run_meta = json.loads(run_json.read_text()) if run_json.is_file() else {}
    counts: dict[str, int] = {}
    writer = BagWriter(out, flush_period_s=60.0)
    try:
        for ch in channels.values():
            writer.add_topic(ch.topic, schemas[ch.schema_id].name, _QOS.get(ch.topic, itf.STREAM))
            counts[ch.topic] = 0
        for msg in sorted(messages, key=lambda m: m.log_time):
            topic = channels[msg.channel_id].topic
            writer.write(topic, msg.log_time, msg.data)
            counts[topic] += 1
        writer.writer.set_custom_data('recovered.from', str(src))
        writer.writer.set_custom_data('recovered.stopped_at', stop)
    finally:
        writer.close(run_meta or None)
    return out, counts, stop


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (2 when nothing could be recovered)."""
    ap = argparse.ArgumentParser(prog='recover', description=__doc__.split('\n')[0])
    ap.add_argument('bag', help='the damaged bag folder (or its .mcap file)')
    ap.add_argument('--out', help='the new bag folder (default <bag>_recovered)')
    args = ap.parse_args(argv)
    try:
        out, counts, stop = recover(args.bag, args.out)
    except BagError as exc:
        print(f'recover: {exc}', file=sys.stderr)
        return 2
    print(f'recovered {sum(counts.values())} messages into {out} (reading stopped at: {stop})')
    for topic, n in sorted(counts.items()):
        print(f'  {topic}: {n}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
