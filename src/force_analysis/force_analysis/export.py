"""Export any topic of a bag to CSV, or to a pandas-ready dict of columns.

Usage::

    python -m force_analysis.export <bag> <topic> [--out file.csv]
    python -m force_analysis.export <bag> force --topic force=/ft/wrench    # a role, as analyze reads it

Every message becomes one row: ``bag_time_ns`` (when the recorder received it),
``stamp_ns`` when the message has a header, and every other field flattened
with dots (``wrench.force.z``); arrays become one column per element, named by
the JointState channel name where there is one (``position.e_f_n``).
:func:`columns` returns the same as a dict of lists, ``pandas.DataFrame(columns(...))``.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .bags import ROLES, BagReadError, parse_topic_remaps
from .runopts import add_topic_option


def _flatten(msg: Any, prefix: str = '') -> dict[str, Any]:
    out: dict[str, Any] = {}
    names = list(getattr(msg, 'name', []) or [])
    for field in getattr(msg, '__dataclass_fields__', {}):
        if field == '__msgtype__':
            continue
        value = getattr(msg, field)
        key = f'{prefix}{field}'
        if hasattr(value, '__dataclass_fields__'):
            if field == 'header':
                out[f'{prefix}stamp_ns'] = value.stamp.sec * 1_000_000_000 + value.stamp.nanosec
                out[f'{prefix}frame_id'] = value.frame_id
            elif field == 'clock' or (hasattr(value, 'sec') and hasattr(value, 'nanosec')):
                out[f'{key}_ns'] = value.sec * 1_000_000_000 + value.nanosec
            else:
                out.update(_flatten(value, key + '.'))
        elif isinstance(value, (list, tuple, np.ndarray)):
            if field == 'name':
                continue
            for i, v in enumerate(value):
                label = names[i] if len(names) == len(value) else str(i)
                out[f'{key}.{label}'] = v.item() if hasattr(v, 'item') else v
        else:
            out[key] = value
    return out


def rows(bag: str | Path, topic: str) -> list[dict[str, Any]]:
    """One flattened dict per message of ``topic``; raises BagReadError naming the problem."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag = Path(bag)
    if not bag.exists():
        raise BagReadError(f'{bag}: no such file or folder')
    topic = '/' + topic.lstrip('/')
    try:
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            if not conns:
                known = ', '.join(sorted({c.topic for c in reader.connections}))
                raise BagReadError(f'{bag}: no topic {topic}; it has: {known}')
            out = []
            for conn, t_ns, raw in reader.messages(connections=conns):
                out.append({'bag_time_ns': t_ns, **_flatten(reader.deserialize(raw, conn.msgtype))})
            return out
    except BagReadError:
        raise
    except Exception as exc:  # noqa: BLE001 - one line for any damaged or foreign file
        raise BagReadError(f'{bag}: cannot read the bag ({str(exc).strip() or type(exc).__name__})') from None


def columns(bag: str | Path, topic: str) -> dict[str, list[Any]]:
    """The topic as columns: ``pandas.DataFrame(columns(bag, topic))``."""
    data = rows(bag, topic)
    keys = list(dict.fromkeys(k for r in data for k in r))
    return {k: [r.get(k) for r in data] for k in keys}


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns 2 on unreadable input."""
    ap = argparse.ArgumentParser(prog='export', description=__doc__.split('\n')[0])
    ap.add_argument('bag')
    ap.add_argument('topic', help=f'e.g. force/wrench or /force_controller/state, or a role ({", ".join(ROLES)}): '
                                  'its topic, remapped by --topic')
    ap.add_argument('--out', help='CSV file (default: standard output)')
    add_topic_option(ap, dest='remaps')
    args = ap.parse_args(argv)
    try:
        topic = {**ROLES, **parse_topic_remaps(args.remaps)}.get(args.topic, args.topic)
        data = rows(args.bag, topic)
    except (BagReadError, ValueError) as exc:
        print(f'export: {exc}', file=sys.stderr)
        return 2
    keys = list(dict.fromkeys(k for r in data for k in r))
    fh = open(args.out, 'w', newline='') if args.out else sys.stdout  # noqa: SIM115
    try:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(data)
    except BrokenPipeError:          # e.g. piped into head
        sys.stderr.close()
    finally:
        if args.out:
            fh.close()
            print(f'wrote {len(data)} rows of {args.topic} to {args.out}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
