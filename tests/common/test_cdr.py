"""Plans, odometry and polygons written and read as CDR bytes, checked against rclpy's serializer."""
import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point32, PolygonInstanceStamped, PoseStamped, Quaternion
from nav_msgs.msg import Odometry, Path
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu

from nmpcb_common.cdr import (
    MalformedMessage,
    decode_odometry,
    decode_path,
    encode_imu,
    encode_odometry,
    encode_path,
    encode_polygon_instance,
)
from nmpcb_common.plan import Plan


def random_plan(seed: int, n: int) -> Plan:
    rng = np.random.default_rng(seed)
    times = 1_700_000_000.0 + np.cumsum(rng.uniform(0.05, 0.2, n))
    poses = np.column_stack([rng.uniform(-50, 50, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
    return Plan(times, poses, np.zeros(n))


def reference_path(plan: Plan, frame_id: str, stamp: Time) -> Path:
    """Build the plan's Path from message objects, as rclpy users would."""
    msg = Path()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    for t, (x, y, yaw) in zip(plan.times, plan.poses):
        pose = PoseStamped()
        pose.header.frame_id = frame_id
        sec = math.floor(t)
        pose.header.stamp = Time(sec=int(sec), nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))
        pose.pose.position.x, pose.pose.position.y = float(x), float(y)
        pose.pose.orientation = Quaternion(z=math.sin(yaw / 2), w=math.cos(yaw / 2))
        msg.poses.append(pose)
    return msg


# Frame names of every length mod 8, so each padding case of a PoseStamped comes up.
@pytest.mark.parametrize('seed, n, frame', [(0, 0, 'odom'), (1, 1, 'map'), (2, 31, 'odom'), (3, 5, 'a'),
                                            (4, 12, 'ab'), (5, 7, 'abcdef'), (6, 9, 'abcdefg'), (7, 3, '')])
def test_a_path_is_the_message_rclpy_serializes_for_the_same_poses(seed, n, frame):
    plan = random_plan(seed, n)
    stamp = Time(sec=1_700_000_123, nanosec=456)
    expected = reference_path(plan, frame, stamp)
    data = encode_path(plan, frame, stamp.sec, stamp.nanosec)
    assert len(data) == len(serialize_message(expected))
    assert deserialize_message(data, Path) == expected


@pytest.mark.parametrize('frame', ['odom', 'map_frame', 'x'])
def test_a_path_from_another_publisher_decodes_to_its_poses(frame):
    plan = random_plan(8, 20)
    got_frame, times, poses = decode_path(serialize_message(reference_path(plan, frame, Time(sec=3))))
    assert got_frame == frame
    np.testing.assert_allclose(times, plan.times, rtol=0, atol=1e-6)
    np.testing.assert_allclose(poses[:, :2], plan.poses[:, :2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (poses[:, 2] - plan.poses[:, 2]))), 0.0, atol=1e-12)


def test_a_path_with_mixed_frame_names_and_3d_poses_decodes_pose_by_pose():
    msg = Path()
    for k, frame in enumerate(['odom', 'a_longer_frame', '']):
        pose = PoseStamped()
        pose.header.frame_id, pose.header.stamp = frame, Time(sec=10 + k)
        pose.pose.position.x, pose.pose.position.z = float(k), 5.0
        pose.pose.orientation = Quaternion(z=math.sin(0.3 * k), w=math.cos(0.3 * k))
        msg.poses.append(pose)
    _, times, poses = decode_path(serialize_message(msg))
    np.testing.assert_allclose(times, [10, 11, 12])
    np.testing.assert_allclose(poses, [[0, 0, 0], [1, 0, 0.6], [2, 0, 1.2]], atol=1e-12)


def test_a_plan_makes_the_round_trip_with_its_speeds():
    plan = Plan.of_timed_poses([100.0, 100.1, 100.2], [[0, 0, 0], [0.2, 0, 0], [0.4, 0, 0]])
    back = Plan.of_timed_poses(*decode_path(encode_path(plan, 'odom', 100, 0))[1:])
    np.testing.assert_allclose(back.speeds, [2.0, 2.0, 0.0])
    stalled = encode_path(Plan(np.array([1.0, 1.0]), np.zeros((2, 3)), np.zeros(2)), 'odom', 0, 0)
    assert Plan.of_timed_poses(*decode_path(stalled)[1:]) is None, 'times that do not increase cannot be tracked'


def reference_odometry() -> Odometry:
    msg = Odometry()
    msg.header.stamp, msg.header.frame_id, msg.child_frame_id = Time(sec=42, nanosec=500_000_000), 'odom', \
        'base_link'
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = 1.5, -2.25, 0.1
    msg.pose.pose.orientation = Quaternion(z=math.sin(0.4), w=math.cos(0.4))
    msg.pose.covariance = [float(k) for k in range(36)]
    msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.angular.z = 1.25, 0.5, -0.3
    msg.twist.covariance = [float(-k) for k in range(36)]
    return msg


@pytest.mark.parametrize('frame, child', [('odom', 'base_link'), ('o', ''), ('odom_frame_x', 'base')])
def test_odometry_decodes_to_its_pose_speed_and_frames(frame, child):
    msg = reference_odometry()
    msg.header.frame_id, msg.child_frame_id = frame, child
    odom = decode_odometry(serialize_message(msg))
    assert (odom.frame_id, odom.child_frame_id) == (frame, child)
    assert odom.stamp == pytest.approx(42.5)
    assert (odom.x, odom.y, odom.speed, odom.yaw_rate) == (1.5, -2.25, 1.25, -0.3)
    assert odom.yaw == pytest.approx(0.8)
    np.testing.assert_allclose(odom.state(), [1.5, -2.25, 1.25, 0.8])


@pytest.mark.parametrize('polygon_id, n, frame', [(0, 0, 'odom'), (7, 3, 'map'), (2**40, 6, 'o'), (-1, 4, 'odom_x')])
def test_a_polygon_instance_is_the_message_rclpy_serializes(polygon_id, n, frame):
    vertices = np.random.default_rng(n).uniform(-20, 20, (n, 2))
    expected = PolygonInstanceStamped()
    expected.header.stamp, expected.header.frame_id = Time(sec=5, nanosec=6), frame
    expected.polygon.id = polygon_id
    expected.polygon.polygon.points = [Point32(x=float(x), y=float(y)) for x, y in vertices]
    data = encode_polygon_instance(polygon_id, vertices, 5, 6, frame)
    reference = serialize_message(expected)
    assert len(data) == len(reference)
    # Point32 holds float32: compare with the message as it comes off the wire.
    assert deserialize_message(data, PolygonInstanceStamped) == deserialize_message(reference, PolygonInstanceStamped)


def test_damaged_bytes_are_a_clear_error_never_anything_else():
    odometry = serialize_message(reference_odometry())
    path = encode_path(random_plan(9, 10), 'odom', 1, 2)
    for data, decode in ((odometry, decode_odometry), (path, decode_path)):
        for cut in range(0, len(data) - 1, 7):
            with pytest.raises(MalformedMessage):
                decode(data[:cut])
        with pytest.raises(MalformedMessage):
            decode(b'\x01' + data[1:])          # big-endian: not what the middleware sends
    huge = bytearray(path)
    count_at = 24                                # after the stamp and 'odom', 4-aligned
    assert int.from_bytes(huge[count_at:count_at + 4], 'little') == 10
    huge[count_at:count_at + 4] = (10**8).to_bytes(4, 'little')
    with pytest.raises(MalformedMessage):
        decode_path(bytes(huge))


@pytest.mark.parametrize('frame, child', [('odom', 'base_link'), ('o', ''), ('odom_frame_x', 'base')])
def test_planar_odometry_is_the_message_rclpy_serializes(frame, child):
    msg = Odometry()
    msg.header.stamp, msg.header.frame_id, msg.child_frame_id = Time(sec=7, nanosec=8), frame, child
    msg.pose.pose.position.x, msg.pose.pose.position.y = 1.5, -2.0
    msg.pose.pose.orientation = Quaternion(z=math.sin(0.35), w=math.cos(0.35))
    msg.twist.twist.linear.x, msg.twist.twist.angular.z = 3.25, -0.5
    data = encode_odometry(7, 8, frame, child, 1.5, -2.0, 0.7, 3.25, -0.5)
    assert len(data) == len(serialize_message(msg))
    assert deserialize_message(data, Odometry) == msg
    assert decode_odometry(data).state() == pytest.approx([1.5, -2.0, 3.25, 0.7])


@pytest.mark.parametrize('frame', ['imu_link', 'i', 'imu_frame_x'])
def test_a_planar_imu_reading_is_the_message_rclpy_serializes(frame):
    msg = Imu()
    msg.header.stamp, msg.header.frame_id = Time(sec=7, nanosec=8), frame
    msg.orientation = Quaternion(z=math.sin(-1.2), w=math.cos(-1.2))
    msg.angular_velocity.z = 0.25
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = -1.5, 0.75, 9.81
    data = encode_imu(7, 8, frame, -2.4, 0.25, -1.5, 0.75, 9.81)
    assert len(data) == len(serialize_message(msg))
    assert deserialize_message(data, Imu) == msg
