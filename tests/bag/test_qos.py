"""Recorded QoS in every form rosbag2 has written it, and the form we write."""
from __future__ import annotations

import pytest

from nmpcb_bag.qos import INFINITE_NS, RecordedQos, parse_offered_qos, playback_qos, qos_dicts, serialize_offered_qos

FOXY_INTS = """- history: 3
  depth: 0
  reliability: 2
  durability: 1
  deadline:
    sec: 2147483647
    nsec: 4294967295
  lifespan:
    sec: 10
    nsec: 0
  liveliness: 1
  liveliness_lease_duration:
    sec: 2147483647
    nsec: 4294967295
  avoid_ros_namespace_conventions: false"""


def test_integer_policies_and_foxy_infinities():
    [qos] = parse_offered_qos(FOXY_INTS)
    assert qos == RecordedQos(history='unknown', depth=0, reliability='best_effort',
                              durability='transient_local', deadline_ns=INFINITE_NS,
                              lifespan_ns=10_000_000_000, liveliness='automatic',
                              liveliness_lease_duration_ns=INFINITE_NS)


def test_version_9_names_and_list_form_round_trip():
    profiles = [RecordedQos(reliability='best_effort', lifespan_ns=1_500_000_000),
                RecordedQos(durability='transient_local', history='keep_last', depth=1)]
    text = serialize_offered_qos(profiles)
    assert 'reliability: best_effort' in text and 'sec: 9223372036' in text
    assert parse_offered_qos(text) == profiles
    assert parse_offered_qos(qos_dicts(profiles)) == profiles


@pytest.mark.parametrize('empty', ['', '   ', None, []])
def test_nothing_recorded_is_no_profiles(empty):
    assert parse_offered_qos(empty) == []


@pytest.mark.parametrize('bad, what', [('- history: 9', 'history'), ('{a: [', 'YAML'),
                                       ('42', 'list'), ('- [1, 2]', 'mapping'),
                                       ('- deadline: 3', 'deadline')])
def test_malformed_qos_says_what_is_wrong(bad, what):
    with pytest.raises(ValueError, match=what):
        parse_offered_qos(bad)


def test_rosbags_reads_our_string_and_list_forms_as_equal():
    """`rosbags` skips a topic whose metadata.yaml QoS differs from the channel's (pitfall 5)."""
    from rosbags.rosbag2.metadata import parse_qos
    profiles = [RecordedQos(reliability='best_effort')]
    assert parse_qos(serialize_offered_qos(profiles)) == parse_qos(qos_dicts(profiles))


def test_playback_uses_the_offer_when_publishers_agree():
    latched = RecordedQos(durability='transient_local')
    assert playback_qos([latched, latched]) == latched
    assert playback_qos([latched, RecordedQos(reliability='best_effort')]) == RecordedQos()
    assert playback_qos([]) == RecordedQos()
