"""The replay node publishing bags onto a live graph.

Our bags (topic order, pace, QoS) and the real SICK LiDAR recording (into the perception node
where it exists).
"""
from __future__ import annotations

import time

from bag_testkit import FR079, fields, needs_fr079, sample_messages, write_sample_bag
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan

from nmpcb_bag.qos import RecordedQos
from nmpcb_bag.reader import read_messages
from nmpcb_bag.replay import publisher_qos
from nmpcb_bringup.launcher import crashed
from nmpcb_common.node import RELIABLE_QOS, SENSOR_QOS
from nmpcb_evaluation.testing import Graph

TYPES = {'/scan': LaserScan, '/odom': Odometry, '/cmd_vel': TwistStamped}


def spaced_messages():
    """Topics 60 ms apart, so their order survives three separate DDS readers."""
    out = []
    for i, (topic, msg, _) in enumerate(sample_messages(count=6)):
        out.append((topic, msg, 1_700_000_000_000_000_000 + i * 60_000_000))
    return out


def test_replay_reproduces_the_topic_sequence_at_the_recorded_pace(tmp_path):
    messages = spaced_messages()
    write_sample_bag(tmp_path / 'b', messages)
    with Graph(config=None) as graph:
        inboxes = {t: graph.subscribe(t.lstrip('/'), cls, SENSOR_QOS if t == '/scan'
                                      else RELIABLE_QOS) for t, cls in TYPES.items()}
        graph.start('mcap_replay', 'nmpcb_bag.replay',
                    params={'bag': str(tmp_path / 'b'), 'wait_for_subscribers': 20.0,
                            'delay': 0.3})
        assert graph.group.wait(lambda: sum(len(v) for v in inboxes.values()) == len(messages)
                                or bool(graph.group.dead()), timeout=30)
        graph.group.wait(lambda: bool(graph.group.dead()), timeout=10)
        codes = graph.stop()
    assert not crashed(codes) and codes['mcap_replay'] == 0, codes
    # Each topic's messages arrive in the recorded order, and every message at its recorded
    # offset from the first (three DDS readers on a loaded machine may deliver 60 ms apart
    # messages of different topics out of order, so the offsets carry the order between topics).
    for topic, inbox in inboxes.items():
        assert [fields(msg) for _, msg in inbox] == [fields(msg) for t, msg, _ in messages if t == topic]
    first_sent = messages[0][2] / 1e9
    first_received = min(at for inbox in inboxes.values() for at, _ in inbox)
    sent = {(t, repr(fields(msg))): at / 1e9 - first_sent for t, msg, at in messages}
    for topic, inbox in inboxes.items():
        for at, msg in inbox:
            assert abs((at - first_received) - sent[(topic, repr(fields(msg)))]) < 0.2, topic
    span = max(at for inbox in inboxes.values() for at, _ in inbox) - first_received
    recorded_span = (messages[-1][2] - messages[0][2]) / 1e9
    assert recorded_span * 0.8 < span < recorded_span * 1.5 + 0.3


def test_publisher_qos_follows_the_recording():
    latched = publisher_qos(RecordedQos(durability='transient_local', depth=0), depth=10)
    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL and latched.depth == 10
    lossy = publisher_qos(RecordedQos(reliability='best_effort', lifespan_ns=2_000_000_000), 5)
    assert lossy.reliability == ReliabilityPolicy.BEST_EFFORT
    assert lossy.lifespan.nanoseconds == 2_000_000_000
    assert publisher_qos(RecordedQos(), 10).reliability == ReliabilityPolicy.RELIABLE


def test_latched_topic_reaches_a_late_subscriber(tmp_path):
    """A topic recorded as transient-local is replayed so.

    A subscriber that joins after the message went out still gets it.
    """
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from nmpcb_bag.definitions import message_definition
    from nmpcb_bag.writer import BagWriter, TopicSpec
    writer = BagWriter(tmp_path / 'latched')
    writer.add_topic(TopicSpec('/map_info', 'std_msgs/msg/String',
                               message_definition('std_msgs/msg/String'),
                               (RecordedQos(durability='transient_local'),)))
    writer.write('/map_info', serialize_message(String(data='hello')), 1)
    writer.close()
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    with Graph(config=None) as graph:
        graph.start('mcap_replay', 'nmpcb_bag.replay',
                    params={'bag': str(tmp_path / 'latched'), 'loop': True, 'delay': 0.0})
        time.sleep(1.0)
        msg = graph.wait_for('map_info', String, timeout=20, qos=latched)
        assert msg.data == 'hello'


@needs_fr079
def test_real_sick_scans_replay_remapped(tmp_path):
    """The SICK recording played ten times as fast, /scan remapped: the bag's scans arrive."""
    recorded = []
    for _, _, _, msg in read_messages(FR079, ['/scan']):
        recorded.append(fields(msg))
        if len(recorded) == 300:
            break
    with Graph(config=None) as graph:
        # Reliable, as the replay offers it (the bag recorded no QoS): none may be lost.
        front = graph.subscribe('front/scan', LaserScan, RELIABLE_QOS)
        graph.start('mcap_replay', 'nmpcb_bag.replay',
                    params={'bag': str(FR079), 'rate': 10.0, 'topics': 'scan',
                            'wait_for_subscribers': 20.0, 'delay': 1.0},
                    remaps={'/scan': '/front/scan'})
        assert graph.group.wait(lambda: len(front) >= 40, timeout=30), len(front)
        graph.stop()
    # The bag's scans, in order, none missing (DDS may still drop a few at the very start,
    # before the subscriber's side of discovery has finished).
    received = [fields(msg) for _, msg in front[:40]]
    start = recorded.index(received[0])
    assert start < 20 and received == recorded[start:start + 40]


@needs_fr079
def test_sick_recording_into_the_perception_node_gives_obstacles():
    """The documented use: real LiDAR + odometry from a bag into scan_to_polygons."""
    from visualization_msgs.msg import Marker, MarkerArray
    with Graph() as graph:
        graph.start('scan_to_polygons', 'nmpcb_perception.perception_node')
        graph.start('mcap_replay', 'nmpcb_bag.replay',
                    params={'bag': str(FR079), 'rate': 5.0, 'wait_for_subscribers': 20.0})
        obstacles = graph.wait_for('obstacles', MarkerArray, lambda m: len(m.markers) > 1,
                                   timeout=40)
    assert obstacles.markers[0].action == Marker.DELETEALL
    assert any(m.type == Marker.LINE_STRIP for m in obstacles.markers[1:])
