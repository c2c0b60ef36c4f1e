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

A split bag (``split_size_bytes`` / ``split_duration_s`` of the writer) holds
its finished parts ``<name>_<k>.mcap`` in the bag folder, each a complete MCAP
file, and the part being written in its sub-folder ``<name>_<k>/``. The new bag
gets the complete parts as they are (copied byte for byte) and the unfinished
part rebuilt as above, under one ``metadata.yaml`` that lists them all.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
from pathlib import Path
from typing import Any

import yaml

from ear_force_common import interfaces as itf

from .bag import METADATA_KEY, BagError, BagWriter, merge_metadata, write_metadata

_QOS = {t.recorded: t.qos for t in itf.TOPICS}
_PART_INDEX = re.compile(r'(.+)_(\d+)\.mcap$')


def _part_files(bag_dir: Path) -> list[Path]:
    """The bag's MCAP files in part order: ``*.mcap`` in the folder, and the open part ``<name>_<k>/<name>_<k>.mcap``.

    ``<name>`` is the folder's name or that of the finished parts (a renamed bag); other sub-folders (other
    bags in a folder of bags) are not parts.
    """
    files = list(bag_dir.glob('*.mcap'))
    prefixes = {bag_dir.name} | {m.group(1) for f in files if (m := _PART_INDEX.fullmatch(f.name))}
    files += [d / f'{d.name}.mcap' for d in bag_dir.iterdir()
              if d.is_dir() and (d / f'{d.name}.mcap').is_file()
              and any(re.fullmatch(re.escape(p) + r'_\d+', d.name) for p in prefixes)]

    def order(f: Path) -> tuple[int, str]:
        match = _PART_INDEX.fullmatch(f.name)
        return (int(match.group(2)) if match else -1, f.name)

    return sorted(files, key=order)


def _complete_part(src: Path, name: str) -> dict[str, Any] | None:
    """The part's own rosbag2 metadata (for the file name ``name``) if ``src`` is a complete MCAP file that carries it.

    None if it is not complete or carries no rosbag2 metadata.

    Complete means a footer and a summary; the rosbags writer also stores the file's rosbag2 metadata in it
    (metadata record ``rosbag2``), which gives its topics, QoS, counts and times without reading the messages.
    """
    from mcap.reader import make_reader

    try:
        with src.open('rb') as fh:
            reader = make_reader(fh)
            if reader.get_summary() is None:
                return None
            for record in reader.iter_metadata():
                if record.name == 'rosbag2' and 'serialized_metadata' in record.metadata:
                    info = yaml.safe_load(record.metadata['serialized_metadata'])
                    break
            else:
                return None
    except Exception:  # noqa: BLE001 - no footer, a damaged summary ...: not a complete part
        return None
    if not isinstance(info, dict) or len(info.get('files') or []) != 1:
        return None
    info['relative_file_paths'] = [name]
    info['files'][0]['path'] = name
    return info


def _read_damaged(src: Path) -> tuple[dict[int, Any], dict[int, Any], list[Any], str]:
    """Schemas, channels and messages of ``src`` up to its first damaged record, and why reading stopped."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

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
    return schemas, channels, messages, stop


def _rebuild_part(src: Path, out: Path, name: str) -> tuple[dict[str, Any] | None, dict[str, int], str]:
    """Write what is readable of the damaged part ``src`` as the complete file ``out/<name>.mcap``.

    Returns its rosbag2 metadata (None if nothing was readable), messages per topic and why reading stopped.
    """
    schemas, channels, messages, stop = _read_damaged(src)
    channels = {cid: ch for cid, ch in channels.items() if ch.schema_id in schemas}
    if not channels:
        return None, {}, f'nothing recoverable (no channel records before the damage: {stop})'
    folder = out / name
    counts: dict[str, int] = {}
    writer = BagWriter(folder, flush_period_s=60.0)
    try:
        for ch in channels.values():
            writer.add_topic(ch.topic, schemas[ch.schema_id].name, _QOS.get(ch.topic, itf.STREAM))
            counts[ch.topic] = 0
        for msg in sorted(messages, key=lambda m: m.log_time):
            if msg.channel_id in channels:
                topic = channels[msg.channel_id].topic
                writer.write(topic, msg.log_time, msg.data)
                counts[topic] += 1
        writer.received.clear()                  # what the recorder received is unknown after a crash
    finally:
        writer.close()
    written = folder / f'{name}.mcap'
    info = yaml.safe_load((folder / 'metadata.yaml').read_text())[METADATA_KEY]
    written.replace(out / written.name)
    shutil.rmtree(folder)
    return info, counts, stop


def recover(path: str | Path, out: str | Path | None = None) -> tuple[Path, dict[str, int], str]:
    """Recover ``path`` into ``out``; returns (new bag, messages per topic, why reading stopped).

    Raises:
        BagError: ``path`` missing, no MCAP file in it, ``out`` exists, or nothing recoverable.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such file or folder')
    bag_dir = path.parent if path.is_file() else path
    parts = [path] if path.is_file() else _part_files(path)
    if not parts:
        raise BagError(f'{path}: no .mcap file to recover')
    out = Path(out) if out else bag_dir.with_name(bag_dir.name + '_recovered')
    try:
        out.mkdir(parents=True)
    except FileExistsError:
        raise BagError(f'{out} exists already, not overwriting') from None
    # The new bag's files are named after it, as rosbag2 names them: <out>.mcap, or <out>_0.mcap ... if split.
    split = len(parts) > 1 or any(re.fullmatch(re.escape(bag_dir.name) + r'_\d+\.mcap', p.name) for p in parts)
    infos: list[dict[str, Any]] = []
    counts: dict[str, int] = {}
    kept: list[str] = []
    stops: list[str] = []
    for src in parts:
        name = f'{out.name}_{len(infos)}' if split else out.name
        info = _complete_part(src, f'{name}.mcap')
        if info is not None:                     # a finished part of a split bag: as it is
            shutil.copy2(src, out / f'{name}.mcap')
            kept.append(src.name)
            part_counts = {t['topic_metadata']['name']: t['message_count'] for t in info['topics_with_message_count']}
        else:
            info, part_counts, stop = _rebuild_part(src, out, name)
            stops.append(stop if len(parts) == 1 else f'{src.name}: {stop}')
        if info is not None:
            infos.append(info)
        for topic, n in part_counts.items():
            counts[topic] = counts.get(topic, 0) + n
    if not infos:
        shutil.rmtree(out)
        raise BagError(f'{parts[0]}: {stops[0] if len(parts) == 1 else "; ".join(stops)}')
    stop = '; '.join(stops) if stops else 'every part complete'
    run_json = bag_dir / 'run.json'
    custom = {'recovered.from': str(parts[0] if len(parts) == 1 else bag_dir), 'recovered.stopped_at': stop}
    if kept:
        custom['recovered.complete_parts'] = ', '.join(kept)
    if run_json.is_file():
        run_meta = json.loads(run_json.read_text())
        if run_meta:
            custom['run'] = json.dumps(run_meta, sort_keys=True, default=str)
            shutil.copy2(run_json, out / 'run.json')
    write_metadata(out, merge_metadata(infos, custom))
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
