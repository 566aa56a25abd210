"""Playback timing on a fake clock: pace, rate, offset, topic filter, loop, bag clock."""
from __future__ import annotations

import pytest
from bag_testkit import sample_messages, write_sample_bag

from nmpcb_bag.playback import PlaybackOptions, Player, schedule
from nmpcb_bag.reader import Bag, BagError

START = 1_700_000_000_000_000_000


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    folder = tmp_path_factory.mktemp('play') / 'b'
    write_sample_bag(folder, sample_messages(count=10, start_ns=START, period_ns=100_000_000))
    return Bag(folder)


class FakeTime:
    def __init__(self):
        self.t = 100.0

    def now(self):
        return self.t

    def sleep(self, dt):
        assert dt > 0
        self.t += dt


def play(bag, **options):
    clock, sent, ticks = FakeTime(), [], []
    player = Player(bag, PlaybackOptions(**options),
                    lambda m: sent.append((clock.t - 100.0, m.topic, m.log_time_ns)),
                    ticks.append, now=clock.now, sleep=clock.sleep)
    stop_after = options.get('loop') and 45
    count = player.run(should_stop=lambda: bool(stop_after) and len(sent) >= stop_after)
    return count, sent, ticks


def test_messages_go_out_at_the_recorded_pace(bag):
    count, sent, _ = play(bag)
    assert count == 30 == len(sent)
    assert [(topic, t) for _, topic, t in sent] == [
        (m.topic, m.log_time_ns) for m in bag.messages()]
    for at, _, log_time in sent:
        assert at == pytest.approx((log_time - START) / 1e9, abs=1e-6)


def test_rate_offset_and_topic_filter(bag):
    _, sent, _ = play(bag, rate=2.0, start_offset_s=0.5, topics=['odom'])
    assert [t for _, _, t in sent] == [START + i * 100_000_000 + 1000 for i in range(5, 10)]
    assert {topic for _, topic, _ in sent} == {'/odom'}
    assert sent[-1][0] == pytest.approx(0.2, abs=1e-6)   # 0.4 s of bag at twice the speed


def test_loop_starts_over_after_the_last_message(bag):
    _, sent, _ = play(bag, loop=True, topics=['/scan'])
    assert len(sent) >= 45
    assert [t for _, _, t in sent[:20]] == [t for _, _, t in sent[:10]] * 2
    # the second pass begins where the bag ends
    assert sent[10][0] == pytest.approx((bag.end_ns - START) / 1e9, abs=1e-6)


def test_clock_shows_bag_time(bag):
    _, sent, ticks = play(bag, rate=0.5, clock_period_s=0.05)
    assert ticks[0] == START
    assert all(b > a for a, b in zip(ticks, ticks[1:]))
    # wall 0.05 s at half speed is 25 ms of bag time
    assert ticks[1] - ticks[0] == pytest.approx(25_000_000, abs=1000)
    assert ticks[-1] <= sent[-1][2]


def test_schedule_never_goes_back_in_time(bag):
    dues = [d.at_s for d in schedule(bag, PlaybackOptions())]
    assert dues == sorted(dues)


@pytest.mark.parametrize('options', [{'rate': 0}, {'rate': -1}, {'start_offset_s': -2},
                                     {'clock_period_s': 0}])
def test_bad_options_are_bag_errors(options):
    with pytest.raises(BagError):
        PlaybackOptions(**options)
