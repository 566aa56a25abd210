"""A Foxglove WebSocket protocol client for the tests: what Foxglove's app does when it connects.

It reads the server's advertisements, subscribes to channels and returns the message data
frames (opcode 1: subscription id, log time, payload).
"""
from __future__ import annotations

import json
import struct
import time
from typing import Dict, Iterable, List, Tuple

from websockets.sync.client import connect

SUBPROTOCOL = 'foxglove.sdk.v1'
MESSAGE_DATA = 1
_MESSAGE_HEADER = struct.Struct('<BIQ')


class FoxgloveClient:
    """Use as a context manager: the connection is open within the block."""

    def __init__(self, url: str, timeout: float = 10.0):
        self._connection = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=timeout, max_size=None)
        self.server_info: dict = {}
        self.channels: Dict[str, dict] = {}      # topic -> the advertised channel
        self._subscriptions: Dict[int, str] = {}
        self._messages: List[Tuple[str, int, bytes]] = []

    def __enter__(self) -> 'FoxgloveClient':
        self.ws = self._connection.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self._connection.__exit__(*exc)

    def _receive(self, timeout: float) -> None:
        frame = self.ws.recv(timeout=timeout)
        if isinstance(frame, bytes):
            opcode, subscription, log_time = _MESSAGE_HEADER.unpack_from(frame)
            if opcode == MESSAGE_DATA and subscription in self._subscriptions:
                self._messages.append((self._subscriptions[subscription], log_time,
                                       frame[_MESSAGE_HEADER.size:]))
            return
        message = json.loads(frame)
        if message['op'] == 'serverInfo':
            self.server_info = message
        elif message['op'] == 'advertise':
            self.channels.update({channel['topic']: channel for channel in message['channels']})
        elif message['op'] == 'unadvertise':
            gone = set(message['channelIds'])
            self.channels = {t: c for t, c in self.channels.items() if c['id'] not in gone}

    def wait_for_channels(self, topics: Iterable[str], timeout: float = 15.0) -> Dict[str, dict]:
        deadline = time.monotonic() + timeout
        topics = set(topics)
        while not topics <= set(self.channels):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise AssertionError(f'not advertised within {timeout} s: {sorted(topics - set(self.channels))}')
            try:
                self._receive(remaining)
            except TimeoutError:
                pass
        return {t: self.channels[t] for t in topics}

    def subscribe(self, topics: Iterable[str]) -> None:
        subscriptions = []
        for topic in topics:
            subscription = len(self._subscriptions) + 1
            self._subscriptions[subscription] = topic
            subscriptions.append({'id': subscription, 'channelId': self.channels[topic]['id']})
        self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subscriptions}))

    def messages(self, topic: str, count: int, timeout: float = 15.0) -> List[Tuple[int, bytes]]:
        """Return the first `count` (log time, payload) of a subscribed topic; AssertionError past the timeout."""
        deadline = time.monotonic() + timeout
        while True:
            found = [(t, data) for name, t, data in self._messages if name == topic]
            if len(found) >= count:
                return found[:count]
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise AssertionError(f'{len(found)} of {count} messages on {topic} within {timeout} s')
            try:
                self._receive(remaining)
            except TimeoutError:
                pass
