"""The live view: the graph's topics over the Foxglove WebSocket protocol, and the layout that shows them."""
import json
import re
import socket
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from foxglove_client import FoxgloveClient
from geometry_msgs.msg import PolygonStamped, PoseStamped
from mcap_ros2._dynamic import generate_dynamic
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import LaserScan

from nmpcb_bag.definitions import message_definition
from nmpcb_bringup.live_view import (
    FOOTPRINT_TYPE,
    TF_TYPE,
    LiveView,
    Mounting,
    footprint_message,
    odometry_pose,
    tf_message,
    tf_message_definition,
)
from nmpcb_bringup.live_view_node import LiveViewParams
from nmpcb_common.cdr import encode_odometry
from nmpcb_common.vehicle import VehicleParams
from nmpcb_evaluation.testing import Graph

LAYOUT = Path(__file__).resolve().parents[2] / 'docs' / 'foxglove' / 'nmpcb.json'


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def listening_addresses(port: int) -> set:
    """Return the local IPv4 addresses listening on a TCP port (from /proc/net/tcp)."""
    found = set()
    for line in Path('/proc/net/tcp').read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        address, hex_port = local.split(':')
        if int(hex_port, 16) == port and state == '0A':       # LISTEN
            found.add(socket.inet_ntoa(bytes.fromhex(address)[::-1]))
    return found


def decode(type_name: str, definition: str, data: bytes):
    """Decode CDR bytes with nothing but the advertised schema, as Foxglove does."""
    return generate_dynamic(type_name, definition)[type_name](data)


def test_the_server_binds_to_loopback_unless_told_otherwise():
    assert LiveViewParams().host == '127.0.0.1'
    view = LiveView(LiveViewParams().host, 0, 'test')
    try:
        assert listening_addresses(view.port) == {'127.0.0.1'}
        assert view.url == f'ws://127.0.0.1:{view.port}'
    finally:
        view.stop()


def test_a_port_in_use_is_an_os_error():
    view = LiveView('127.0.0.1', 0, 'test')
    try:
        with pytest.raises(OSError, match='cannot serve'):
            LiveView('127.0.0.1', view.port, 'test')
    finally:
        view.stop()


def test_a_client_sees_the_channel_with_its_schema_and_gets_the_bytes_unchanged():
    view = LiveView('127.0.0.1', 0, 'test')
    definition = message_definition('nav_msgs/msg/Path')
    view.advertise('/plan', 'nav_msgs/msg/Path', definition)
    plan = PathMsg()
    plan.header.frame_id = 'odom'
    plan.poses = [PoseStamped(), PoseStamped()]
    data = serialize_message(plan)
    try:
        with FoxgloveClient(view.url) as client:
            channel = client.wait_for_channels(['/plan'])['/plan']
            assert (channel['encoding'], channel['schemaEncoding']) == ('cdr', 'ros2msg')
            assert (channel['schemaName'], channel['schema']) == ('nav_msgs/msg/Path', definition)
            assert view.demand.topics() == frozenset()
            client.subscribe(['/plan'])
            deadline = time.monotonic() + 5.0
            while not view.demand.topics() and time.monotonic() < deadline:
                time.sleep(0.01)
            assert view.demand.topics() == frozenset({'/plan'})
            view.log('/plan', data, 123)
            [(log_time, payload)] = client.messages('/plan', 1)
            assert (log_time, payload) == (123, data)
            assert decode('nav_msgs/msg/Path', definition, payload).header.frame_id == 'odom'
        deadline = time.monotonic() + 5.0
        while view.demand.topics() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert view.demand.topics() == frozenset()      # the client gone, nobody watches
    finally:
        view.stop()


def test_the_footprint_and_the_transforms_follow_the_odometry():
    vehicle = VehicleParams()
    odometry = encode_odometry(12, 500, 'odom', 'base_link', 3.0, -2.0, 0.5, 1.0, 0.0)
    pose = odometry_pose(odometry)
    assert (pose.sec, pose.nanosec, pose.x, pose.y) == (12, 500, 3.0, -2.0)
    assert pose.yaw == pytest.approx(0.5)

    footprint = deserialize_message(footprint_message(pose, vehicle), PolygonStamped)
    assert (footprint.header.frame_id, footprint.header.stamp.sec, footprint.header.stamp.nanosec) == ('odom', 12, 500)
    corners = np.array([[p.x, p.y] for p in footprint.polygon.points])
    np.testing.assert_allclose(corners, vehicle.footprint(3.0, -2.0, 0.5).vertices, atol=1e-5)
    assert decode(FOOTPRINT_TYPE, message_definition(FOOTPRINT_TYPE), footprint_message(pose, vehicle))

    tf = decode(TF_TYPE, tf_message_definition(), tf_message(pose, Mounting('laser', 1.5, 0.1, 0.2)))
    odom_to_base, base_to_laser = tf.transforms
    assert (odom_to_base.header.frame_id, odom_to_base.child_frame_id) == ('odom', 'base_link')
    assert (odom_to_base.transform.translation.x, odom_to_base.transform.translation.y) == (3.0, -2.0)
    assert odom_to_base.transform.rotation.z == pytest.approx(np.sin(0.25))
    assert (base_to_laser.header.frame_id, base_to_laser.child_frame_id) == ('base_link', 'laser')
    assert (base_to_laser.transform.translation.x, base_to_laser.transform.translation.y) == (1.5, 0.1)
    assert base_to_laser.transform.rotation.w == pytest.approx(np.cos(0.1))
    assert base_to_laser.header.stamp.sec == 12


def live_view_status(msg: DiagnosticArray) -> dict:
    return {kv.key: kv.value for status in msg.status if status.name.endswith('/live_view') for kv in status.values}


def stamp(scan: LaserScan) -> tuple:
    return scan.header.stamp.sec, scan.header.stamp.nanosec


@pytest.mark.slow
def test_a_client_of_the_running_graph_decodes_what_the_graph_published():
    port = free_port()
    with Graph() as graph:
        graph.subscribe('scan', LaserScan)
        graph.start('ackermann_sim', 'nmpcb_sim.sim_node')
        graph.start('live_view', 'nmpcb_bringup.live_view_node', params={'port': port})
        graph.wait_for('diagnostics', DiagnosticArray, lambda m: live_view_status(m).get('subscriptions') == '0',
                       timeout=30)
        # The scans are best effort: this process's subscriber and the view's each match the sim's
        # publisher in their own time (at times seconds apart) and miss the scans sent before. So
        # this one is receiving before the client watches, and the client's scans are compared with
        # the ones received here: most of them, since best effort may drop any.
        graph.wait_for('scan', LaserScan, since=0.0, timeout=30)
        with FoxgloveClient(f'ws://127.0.0.1:{port}') as client:
            topics = ['/scan', '/odom', '/sim/ground_truth', '/live_view/footprint', '/live_view/tf']
            channels = client.wait_for_channels(topics)
            assert channels['/scan']['schemaName'] == 'sensor_msgs/msg/LaserScan'
            assert channels['/scan']['schema'] == message_definition('sensor_msgs/msg/LaserScan')
            assert {(c['encoding'], c['schemaEncoding']) for c in channels.values()} == {('cdr', 'ros2msg')}
            client.subscribe(topics)

            forwarded = [deserialize_message(data, LaserScan) for _, data in client.messages('/scan', 5)]
            assert {scan.header.frame_id for scan in forwarded} == {'laser'}
            # A later scan here: this subscriber has received all it will of the forwarded ones.
            graph.wait_for('scan', LaserScan, lambda m: stamp(m) > stamp(forwarded[-1]), since=0.0)
            received = {stamp(scan): scan for scan in graph.messages('scan', LaserScan)}
            both = [(scan, received[stamp(scan)]) for scan in forwarded if stamp(scan) in received]
            assert len(both) >= 3, f'{len(both)} of the 5 forwarded scans received here'
            for scan, same in both:
                np.testing.assert_array_equal(np.array(scan.ranges), np.array(same.ranges))
            odometry = deserialize_message(client.messages('/odom', 1)[0][1], Odometry)
            assert odometry.child_frame_id == 'base_link'
            # Latched: the scenario's obstacles reach a client that came later.
            ground_truth = channels['/sim/ground_truth']
            truth = decode(ground_truth['schemaName'], ground_truth['schema'],
                           client.messages('/sim/ground_truth', 1)[0][1])
            assert truth.markers
            footprint = deserialize_message(client.messages('/live_view/footprint', 1)[0][1], PolygonStamped)
            assert footprint.header.frame_id == 'odom' and len(footprint.polygon.points) == 4
            tf = client.channels['/live_view/tf']
            transforms = decode(tf['schemaName'], tf['schema'], client.messages('/live_view/tf', 1)[0][1])
            assert [t.child_frame_id for t in transforms.transforms] == ['base_link', 'laser']
        # The client gone, the view holds no subscription on the graph.
        graph.wait_for('diagnostics', DiagnosticArray, lambda m: live_view_status(m).get('subscriptions') == '0',
                       timeout=10)


def script_topics(layout: dict, export: str) -> set:
    """Return the input or output topics the layout's user scripts declare (`export const inputs = [...]`)."""
    topics = set()
    for script in layout['userNodes'].values():
        declared = re.search(rf'export const {export} = (.*);', script['sourceCode']).group(1)
        topics |= set(json.loads(declared if declared.startswith('[') else f'[{declared}]'))
    return topics


def panel_topics(layout: dict) -> set:
    """Return every topic the layout's panels name."""
    topics = set()
    for config in layout['configById'].values():
        topics |= set(config.get('topics', {}))
        topics |= {path['value'].split('.')[0] for path in config.get('paths', [])}
    return topics


def test_the_layout_is_a_foxglove_layout_of_topics_the_graph_publishes():
    layout = json.loads(LAYOUT.read_text())
    assert {'configById', 'layout', 'globalVariables', 'userNodes', 'playbackConfig'} <= set(layout)
    # The topic contract's (docs/design.md) and the live view's own channels.
    graph_topics = {'/scan', '/obstacles', '/plan', '/local_plan', '/cmd_vel', '/diagnostics', '/odom',
                    '/goal_pose', '/sim/ground_truth', '/live_view/footprint', '/live_view/tf'}
    assert script_topics(layout, 'inputs') <= graph_topics
    assert panel_topics(layout) <= graph_topics | script_topics(layout, 'output')
    assert {'/scan', '/obstacles', '/plan', '/local_plan', '/live_view/footprint'} <= panel_topics(layout)
    panels = set(layout['configById'])
    assert set(re.findall(r'[0-9A-Za-z]+![0-9A-Za-z]+', json.dumps(layout['layout']))) == panels
