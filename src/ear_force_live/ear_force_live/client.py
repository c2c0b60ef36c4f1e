"""A Foxglove WebSocket protocol client (the protocol the Foxglove app speaks): for the tests and the benchmark.

It connects to a live view (retrying until ``connect_timeout_s``), subscribes to channels by topic and
collects ``(log time [ns], JSON message)`` per topic in a thread of its own, until the server closes
the connection. Protocol: ``foxglove.sdk.v1`` (as ``foxglove.websocket.v1``: JSON ``serverInfo`` and
``advertise`` text frames; binary message-data frames: opcode 0x01, uint32 subscription id, uint64 log
time, payload).
"""

from __future__ import annotations

import json
import socket
import struct
import threading
import time
from typing import Any

SUBPROTOCOLS = ('foxglove.sdk.v1', 'foxglove.websocket.v1')
"""What the client offers: foxglove-sdk 0.30 serves the first (the app speaks both), foxglove_bridge the second."""


def free_port() -> int:
    """A TCP port free on loopback right now (for a live view started with it; another process may take it)."""
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


class FoxgloveClient:
    """Connects to a live view, subscribes to channels by topic, collects (log time [ns], JSON message) per topic."""

    def __init__(self, url: str, topics: list[str], connect_timeout_s: float = 60.0) -> None:
        """``topics``: the channels to subscribe to (by Foxglove topic, ``/live/force`` ...)."""
        self.url, self.topics = url, topics
        self.received: dict[str, list[tuple[int, dict[str, Any]]]] = {t: [] for t in topics}
        self.advertised: dict[str, dict[str, Any]] = {}
        self.subscribed = threading.Event()
        self.error: BaseException | None = None
        self.subprotocol = ''
        self.connect_timeout_s = connect_timeout_s
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        from websockets.exceptions import ConnectionClosed
        from websockets.sync.client import connect

        deadline = time.monotonic() + self.connect_timeout_s
        while True:
            try:
                with connect(self.url, subprotocols=list(SUBPROTOCOLS), open_timeout=2.0,
                             max_size=None) as ws:
                    self._session(ws)
                return
            except ConnectionClosed:
                return                                   # the server stopped: the run is over
            except (OSError, TimeoutError) as exc:       # not up yet (refused), or gone meanwhile
                if self.advertised or time.monotonic() > deadline:
                    self.error = None if self.advertised else exc
                    return
                time.sleep(0.05)
            except Exception as exc:             # noqa: BLE001 - reported to the caller (self.error)
                self.error = exc
                return

    def _session(self, ws: Any) -> None:
        if ws.subprotocol not in SUBPROTOCOLS:
            raise ConnectionError(f'the server speaks {ws.subprotocol!r}, not {" or ".join(SUBPROTOCOLS)}')
        self.subprotocol = ws.subprotocol
        sub_topic: dict[int, str] = {}
        while True:
            frame = ws.recv()
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get('op') == 'advertise':
                    subs = []
                    for c in msg['channels']:
                        self.advertised[c['topic']] = c
                        if c['topic'] in self.topics:
                            sid = len(sub_topic) + 1
                            sub_topic[sid] = c['topic']
                            subs.append({'id': sid, 'channelId': c['id']})
                    if subs:
                        ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))
                    if len(sub_topic) == len(self.topics):
                        self.subscribed.set()
                continue
            if frame[0] == 0x01:                     # message data: op, subscription id, log time, payload
                sid, log_time = struct.unpack_from('<IQ', frame, 1)
                self.received[sub_topic[sid]].append((log_time, json.loads(frame[13:])))
