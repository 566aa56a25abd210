"""Shared pieces of the bag tests: sample messages, a bag written from them, a ROS child's environment.

The module is imported by name: a second conftest module would clash with the other suites'
conftest.py files.
"""
from __future__ import annotations

import errno
import math
import os
import sys
from pathlib import Path
from typing import Dict, List, Tuple

import pytest

from nmpcb_evaluation.recorded import HOKUYO_BAG, SICK_BAG, recording_path

# rosbag2's own MCAP test bags (tests/data/README.md), under their paths in ros2/rosbag2.
ROSBAG2_FILES = Path(__file__).resolve().parents[1] / 'data' / 'rosbag2'
# The real LiDAR recordings, where nmpcb_evaluation.recorded finds them (None when missing).
FR079 = recording_path(SICK_BAG)
CCNY = recording_path(HOKUYO_BAG)

# The repository cannot ship the Freiburg recording (its README says how to make it).
needs_fr079 = pytest.mark.skipif(FR079 is None, reason=f'{SICK_BAG} not available (made from its public log)')


def sample_messages(count: int = 20, start_ns: int = 1_700_000_000_000_000_000,
                    period_ns: int = 50_000_000) -> List[Tuple[str, object, int]]:
    """(topic, message, log time ns): LaserScan, Odometry and TwistStamped interleaved.

    Each has values that differ per message so reordering or loss shows.
    """
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import LaserScan
    out = []
    for i in range(count):
        t = start_ns + i * period_ns
        stamp_sec, stamp_nsec = divmod(t, 1_000_000_000)
        scan = LaserScan()
        scan.header.frame_id = 'laser'
        scan.header.stamp.sec, scan.header.stamp.nanosec = stamp_sec, stamp_nsec
        scan.angle_min, scan.angle_max = -math.pi / 2, math.pi / 2
        scan.angle_increment = math.pi / 8
        scan.range_min, scan.range_max = 0.05, 30.0
        scan.ranges = [1.0 + 0.25 * i + 0.5 * k for k in range(9)]
        scan.ranges[3] = float('inf')
        odom = Odometry()
        odom.header.frame_id, odom.child_frame_id = 'odom', 'base_link'
        odom.header.stamp = scan.header.stamp
        odom.pose.pose.position.x = 0.1 * i
        odom.pose.pose.orientation.w = 1.0
        odom.twist.twist.linear.x = 1.0 + 0.01 * i
        odom.pose.covariance[0] = 0.001 * i
        cmd = TwistStamped()
        cmd.header.frame_id = 'base_link'
        cmd.header.stamp = scan.header.stamp
        cmd.twist.linear.x, cmd.twist.angular.z = 0.5 * i, -0.1 * i
        out += [('/scan', scan, t), ('/odom', odom, t + 1000), ('/cmd_vel', cmd, t + 2000)]
    return out


def write_sample_bag(folder: Path, messages=None, **options) -> Dict[str, int]:
    """Write a bag of `messages` (default sample_messages()) with BagWriter.

    It gets a topic that never gets a message too. Returns the message count per topic.
    """
    from rclpy.serialization import serialize_message

    from nmpcb_bag.definitions import message_definition, type_hash
    from nmpcb_bag.qos import RecordedQos
    from nmpcb_bag.writer import BagWriter, TopicSpec, WriterOptions
    messages = sample_messages() if messages is None else messages
    writer = BagWriter(folder, WriterOptions(**options))
    qos = {'/scan': RecordedQos(reliability='best_effort'),
           '/odom': RecordedQos(), '/cmd_vel': RecordedQos(depth=1)}
    counts: Dict[str, int] = {}
    for topic, msg, log_time in messages:
        if topic not in counts:
            type_name = type_name_of(msg)
            writer.add_topic(TopicSpec(topic, type_name, message_definition(type_name),
                                       (qos.get(topic, RecordedQos()),), type_hash(type_name)))
            counts[topic] = 0
        writer.write(topic, serialize_message(msg), log_time)
        counts[topic] += 1
    writer.add_topic(TopicSpec('/silent', 'std_msgs/msg/String',
                               message_definition('std_msgs/msg/String'), (RecordedQos(),),
                               type_hash('std_msgs/msg/String')))
    writer.close()
    counts['/silent'] = 0
    return counts


def type_name_of(msg) -> str:
    module = type(msg).__module__.split('.')
    return f'{module[0]}/{module[1]}/{type(msg).__name__}'


def fields(msg) -> dict:
    """Return a message's field values as plain Python (rclpy message, rosbags or mcap_ros2 object).

    float32s are rounded through float32 so a value compares equal before and after CDR.
    """
    import numpy as np
    if hasattr(msg, 'get_fields_and_field_types'):
        names = list(msg.get_fields_and_field_types())
    elif hasattr(msg, '__dataclass_fields__'):
        names = [n for n in msg.__dataclass_fields__ if n != '__msgtype__']
    else:
        names = [n for n in msg.__slots__ if not n.startswith('_')] if hasattr(msg, '__slots__') \
            else [n for n in vars(msg) if not n.startswith('_')]
    out = {}
    for name in names:
        value = getattr(msg, name)
        if isinstance(value, (str, bool, int)):
            out[name] = value
        elif isinstance(value, float):
            out[name] = float(np.float32(value))
        elif isinstance(value, (list, tuple, np.ndarray)) or hasattr(value, 'tolist'):
            items = value.tolist() if hasattr(value, 'tolist') else list(value)
            out[name] = [fields(v) if not isinstance(v, (int, float, str, bool)) else
                         (float(np.float32(v)) if isinstance(v, float) else v) for v in items]
        else:
            out[name] = fields(value)
    return out


def subprocess_env(domain_id: int) -> dict:
    """Return the environment for a ROS child process.

    ros_from_pypi pitfall 1: the wheels' bootstrap flag and LD_LIBRARY_PATH travel together,
    since we copy the whole environment.
    """
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    return env


PYTHON = sys.executable


class FullDisk:
    """A file object that accepts `room` bytes in all, then fails as a full disk does."""

    room = 0

    def __init__(self, path, mode):
        self._file = open(path, mode)

    def write(self, data):
        if FullDisk.room < len(data):
            raise OSError(errno.ENOSPC, 'No space left on device')
        FullDisk.room -= len(data)
        return self._file.write(data)

    def __getattr__(self, name):
        return getattr(self._file, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._file.close()
