"""A Foxglove WebSocket protocol client for the tests: what Foxglove's app does when it connects.

It reads the server's advertisements, subscribes to channels and returns the message data
frames (opcode 1: subscription id, log time, payload). A subscription the server rejects as to a
channel it does not know, though it advertised it, is sent again (see _resubscribe_if_rejected).
"""
from __future__ import annotations

import json
import re
import struct
import time
from typing import Dict, Iterable, List, Tuple

from websockets.sync.client import connect

SUBPROTOCOL = 'foxglove.sdk.v1'
MESSAGE_DATA = 1
_MESSAGE_HEADER = struct.Struct('<BIQ')
STATUS_ERROR = 2
_UNKNOWN_CHANNEL = re.compile(r'Unknown channel ID: (\d+)')


class FoxgloveClient:
    """Use as a context manager: the connection is open within the block."""

    def __init__(self, url: str, timeout: float = 10.0):
        self._connection = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=timeout, max_size=None)
        self.server_info: dict = {}
        self.channels: Dict[str, dict] = {}      # topic -> the advertised channel
        self._subscriptions: Dict[int, Tuple[str, int]] = {}     # subscription id -> topic, channel id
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
                topic, _ = self._subscriptions[subscription]
                self._messages.append((topic, log_time, frame[_MESSAGE_HEADER.size:]))
            return
        message = json.loads(frame)
        if message['op'] == 'serverInfo':
            self.server_info = message
        elif message['op'] == 'advertise':
            self.channels.update({channel['topic']: channel for channel in message['channels']})
        elif message['op'] == 'unadvertise':
            gone = set(message['channelIds'])
            self.channels = {t: c for t, c in self.channels.items() if c['id'] not in gone}
        elif message['op'] == 'status' and message['level'] == STATUS_ERROR:
            self._resubscribe_if_rejected(message['message'])

    def _resubscribe_if_rejected(self, error: str) -> None:
        # foxglove-sdk 0.30 sends a client a channel's advertisement before it records the channel
        # as advertised to that client: a subscription that comes back in that moment is rejected,
        # "Unknown channel ID". The channel still advertised, the same subscription again succeeds.
        rejected = _UNKNOWN_CHANNEL.fullmatch(error)
        if rejected is None:
            return
        channel_id = int(rejected.group(1))
        if channel_id not in {channel['id'] for channel in self.channels.values()}:
            return
        again = [{'id': subscription, 'channelId': channel_id}
                 for subscription, (_, subscribed) in self._subscriptions.items() if subscribed == channel_id]
        if again:
            self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': again}))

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
            channel_id = self.channels[topic]['id']
            self._subscriptions[subscription] = (topic, channel_id)
            subscriptions.append({'id': subscription, 'channelId': channel_id})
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
