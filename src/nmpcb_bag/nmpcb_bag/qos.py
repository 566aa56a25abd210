"""The QoS a bag records for each topic (`offered_qos_profiles`), read and written.

It is read in every form rosbag2 has written it, and written back out in the form Jazzy's
rosbag2 writes (metadata version 9).

Forms met in real bags: a YAML *string* holding a list (metadata.yaml up to version 8, and MCAP
channel metadata always), a YAML *list* (metadata.yaml version 9), policies as integers (up to
version 8) or as names (version 9), Foxy's 'infinite' durations that are really finite numbers,
and an empty string when nothing was recorded. No rclpy here: replay converts to rclpy QoS.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, List, Sequence

import yaml

INFINITE_NS = 2 ** 63 - 1
_NS_PER_S = 1_000_000_000

# Integer codes of rmw's enums, as rosbag2 wrote them before metadata version 9.
_HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
_RELIABILITY = {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                4: 'best_available'}
_DURABILITY = {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
               4: 'best_available'}
# 2 was MANUAL_BY_NODE, deprecated and removed; nothing offers it any more.
_LIVELINESS = {0: 'system_default', 1: 'automatic', 2: 'system_default', 3: 'manual_by_topic',
               4: 'unknown', 5: 'best_available'}

# What Foxy-era RMWs reported for "infinite" (sec, nsec); rosbag2 maps them to infinite too.
_FOXY_INFINITE = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF)}


@dataclass(frozen=True)
class RecordedQos:
    """One publisher's offered QoS as recorded.

    Durations in ns; INFINITE_NS = infinite, 0 = unspecified (the RMW default).
    """

    history: str = 'unknown'
    depth: int = 0
    reliability: str = 'reliable'
    durability: str = 'volatile'
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = 'automatic'
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False


def _policy(value: Any, codes: Dict[int, str], what: str) -> str:
    if isinstance(value, bool):
        raise ValueError(f'{what}: {value!r} is not a QoS policy')
    if isinstance(value, int):
        if value not in codes:
            raise ValueError(f'{what}: unknown code {value}')
        return codes[value]
    if isinstance(value, str):
        name = value.strip().lower()
        if name not in codes.values():
            raise ValueError(f'{what}: unknown policy {value!r}')
        return name
    raise ValueError(f'{what}: {value!r} is not a QoS policy')


def _duration_ns(value: Any, what: str) -> int:
    if not isinstance(value, dict) or 'sec' not in value or 'nsec' not in value:
        raise ValueError(f'{what}: expected {{sec, nsec}}, got {value!r}')
    sec, nsec = int(value['sec']), int(value['nsec'])
    if (sec, nsec) in _FOXY_INFINITE:
        return INFINITE_NS
    total = sec * _NS_PER_S + nsec
    return INFINITE_NS if total >= INFINITE_NS else total


def _profile(item: Any) -> RecordedQos:
    if not isinstance(item, dict):
        raise ValueError(f'expected a mapping per profile, got {item!r}')
    defaults = RecordedQos()
    return RecordedQos(
        history=_policy(item.get('history', 'unknown'), _HISTORY, 'history'),
        depth=int(item.get('depth', 0)),
        reliability=_policy(item.get('reliability', defaults.reliability), _RELIABILITY,
                            'reliability'),
        durability=_policy(item.get('durability', defaults.durability), _DURABILITY,
                           'durability'),
        deadline_ns=_duration_ns(item['deadline'], 'deadline') if 'deadline' in item
        else INFINITE_NS,
        lifespan_ns=_duration_ns(item['lifespan'], 'lifespan') if 'lifespan' in item
        else INFINITE_NS,
        liveliness=_policy(item.get('liveliness', defaults.liveliness), _LIVELINESS,
                           'liveliness'),
        liveliness_lease_duration_ns=_duration_ns(item['liveliness_lease_duration'],
                                                  'liveliness_lease_duration')
        if 'liveliness_lease_duration' in item else INFINITE_NS,
        avoid_ros_namespace_conventions=bool(item.get('avoid_ros_namespace_conventions', False)),
    )


def parse_offered_qos(value: Any) -> List[RecordedQos]:
    """Profiles from any recorded form (YAML string, list, None/'').

    Raises ValueError naming what is wrong.
    """
    if value is None:
        return []
    if isinstance(value, str):
        if not value.strip():
            return []
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as err:
            raise ValueError(f'not YAML: {err}') from None
        if value is None:
            return []
    if not isinstance(value, list):
        raise ValueError(f'expected a list of profiles, got {type(value).__name__}')
    return [_profile(item) for item in value]


def _duration_dict(ns: int) -> Dict[str, int]:
    return {'sec': ns // _NS_PER_S, 'nsec': ns % _NS_PER_S}


def qos_dicts(profiles: Sequence[RecordedQos]) -> List[Dict[str, Any]]:
    """Return the version-9 list form, keys in rosbag2's order (metadata.yaml holds this)."""
    return [{
        'history': p.history,
        'depth': p.depth,
        'reliability': p.reliability,
        'durability': p.durability,
        'deadline': _duration_dict(p.deadline_ns),
        'lifespan': _duration_dict(p.lifespan_ns),
        'liveliness': p.liveliness,
        'liveliness_lease_duration': _duration_dict(p.liveliness_lease_duration_ns),
        'avoid_ros_namespace_conventions': p.avoid_ros_namespace_conventions,
    } for p in profiles]


def serialize_offered_qos(profiles: Sequence[RecordedQos]) -> str:
    """Return the YAML string form (MCAP channel metadata holds this)."""
    if not profiles:
        return ''
    return yaml.safe_dump(qos_dicts(profiles), sort_keys=False,
                          default_flow_style=False).rstrip('\n')


def playback_qos(profiles: Sequence[RecordedQos]) -> RecordedQos:
    """Return the QoS to offer when replaying a topic, as rosbag2 chooses it.

    That is the recorded offer when all publishers agreed on the policies that decide
    matching, else the default (reliable, volatile). History is ours to choose (the graph
    reports none), so it is left 'unknown'.
    """
    if not profiles:
        return RecordedQos()
    first = profiles[0]
    key = (first.reliability, first.durability, first.deadline_ns, first.liveliness,
           first.liveliness_lease_duration_ns)
    if all((p.reliability, p.durability, p.deadline_ns, p.liveliness,
            p.liveliness_lease_duration_ns) == key for p in profiles):
        return first
    return RecordedQos()
