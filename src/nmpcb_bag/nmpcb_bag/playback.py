"""When to publish each message of a bag, and the bag time a replayed `/clock` shows.

Messages keep the recorded pace scaled by a rate, from a start offset, optionally looping.
No rclpy here: the replay node hands in its publish functions, tests a fake clock.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Iterator, Optional, Sequence

from nmpcb_bag.reader import Bag, BagError, RawMessage

_NS = 1e9
# A looped bag whose messages all share one time would otherwise be republished in a busy loop.
_MIN_PASS_S = 0.01
# Closer than this to its time counts as due (sleeping a few ns would not move the clock).
_ON_TIME_S = 1e-9


@dataclass(frozen=True)
class PlaybackOptions:
    rate: float = 1.0                       # 2.0 plays twice as fast
    start_offset_s: float = 0.0             # skip this much of the bag's beginning
    topics: Optional[Sequence[str]] = None  # None = all
    loop: bool = False
    clock_period_s: Optional[float] = None  # publish bag time this often; None = never

    def __post_init__(self):
        if not self.rate > 0:
            raise BagError(f'rate must be positive, not {self.rate}')
        if self.start_offset_s < 0:
            raise BagError(f'start offset must not be negative, not {self.start_offset_s}')
        if self.clock_period_s is not None and not self.clock_period_s > 0:
            raise BagError(f'clock period must be positive, not {self.clock_period_s}')


@dataclass(frozen=True)
class Due:
    at_s: float          # seconds after playback started
    pass_start_s: float  # when the pass (loop) this message belongs to started
    message: RawMessage


def schedule(bag: Bag, options: PlaybackOptions) -> Iterator[Due]:
    """Messages with the time each is due.

    A message recorded earlier than the one before it (clock jump, out-of-order chunks) is due
    at once rather than in the past.
    """
    if bag.start_ns is None:
        return
    first_ns = bag.start_ns + int(options.start_offset_s * _NS)
    pass_length_s = max(_MIN_PASS_S, (bag.end_ns - first_ns) / _NS / options.rate)
    pass_start = 0.0
    while True:
        played = False
        for message in bag.messages(options.topics, start_ns=first_ns):
            played = True
            yield Due(pass_start + max(0, message.log_time_ns - first_ns) / _NS / options.rate,
                      pass_start, message)
        if not (options.loop and played):
            return
        pass_start += pass_length_s


class Player:
    """Publishes a bag's messages on time.

    `publish(message)` sends one; `publish_clock(ns)`, if given, the bag time every clock period.
    """

    def __init__(self, bag: Bag, options: PlaybackOptions,
                 publish: Callable[[RawMessage], None],
                 publish_clock: Optional[Callable[[int], None]] = None,
                 now: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep):
        self.bag, self.options = bag, options
        self._publish, self._publish_clock = publish, publish_clock
        self._now, self._sleep = now, sleep
        self.published = 0

    def bag_time_ns(self, elapsed_s: float, pass_start_s: float) -> int:
        first_ns = self.bag.start_ns + int(self.options.start_offset_s * _NS)
        return first_ns + int((elapsed_s - pass_start_s) * self.options.rate * _NS)

    def run(self, should_stop: Callable[[], bool] = lambda: False) -> int:
        """Play until the bag (or, looping, `should_stop`) ends; returns messages published."""
        clock_period = self.options.clock_period_s if self._publish_clock else None
        start = self._now()
        next_tick = 0.0
        for due in schedule(self.bag, self.options):
            while True:
                if should_stop():
                    return self.published
                elapsed = self._now() - start
                if clock_period is not None and elapsed >= next_tick - _ON_TIME_S:
                    self._publish_clock(self.bag_time_ns(elapsed, due.pass_start_s))
                    next_tick = elapsed + clock_period
                if elapsed >= due.at_s - _ON_TIME_S:
                    break
                wake = due.at_s if clock_period is None else min(due.at_s, next_tick)
                # Short naps keep Ctrl-C and should_stop responsive during long gaps.
                self._sleep(min(wake - elapsed, 0.1))
            self._publish(due.message)
            self.published += 1
        return self.published
