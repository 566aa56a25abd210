"""The graph's busiest messages straight to and from their CDR bytes: plans, odometry, IMU, polygons.

rclpy builds a Python object per field on both sides of a topic: a 30-pose nav_msgs/Path is
over a hundred of them, a nav_msgs/Odometry at 50 Hz about twenty, each message a fraction of a
millisecond of a node's cycle. These functions write and read the serialized message (plain
CDR, little endian, as the ROS 2 middlewares exchange it) with numpy. Publishers send the bytes
as they are (`publish(bytes)`); subscribers take them raw (`raw=True`). The wire format, and so
RViz, Nav2 tools and the recorder, see the same messages as before: the bytes are what rclpy's
serializer writes, but for the padding, which rclpy leaves as it was in memory and these
functions zero. The obstacle MarkerArray has its own module, `marker_cdr`.

No rclpy here.
"""
from __future__ import annotations

import math
import struct
from typing import NamedTuple, Tuple

import numpy as np

from nmpcb_common.plan import Plan

# Encapsulation: CDR, little endian (rmw's serialized messages start so).
CDR_LE = b'\x00\x01\x00\x00'
HEADER = 4
U32 = struct.Struct('<I')
STAMP = struct.Struct('<iI')      # builtin_interfaces/Time


class MalformedMessage(ValueError):
    """The bytes are not the expected message in little-endian CDR."""


class Writer:
    """A serialized message, built field by field; alignment counts from the encapsulation header's end."""

    def __init__(self):
        self.buf = bytearray(CDR_LE)

    def align(self, n: int) -> None:
        pad = -(len(self.buf) - HEADER) % n
        if pad:
            self.buf += b'\x00' * pad

    def pack(self, fmt: str, *values, alignment: int) -> None:
        self.align(alignment)
        self.buf += struct.pack('<' + fmt, *values)

    def string(self, text: str) -> None:
        data = text.encode('utf-8')
        self.pack('I', len(data) + 1, alignment=4)
        self.buf += data + b'\x00'

    def header(self, sec: int, nanosec: int, frame_id: str) -> None:
        self.pack('iI', sec, nanosec, alignment=4)
        self.string(frame_id)

    def array(self, values: np.ndarray, alignment: int) -> None:
        self.align(alignment)
        self.buf += values.tobytes()


class Reader:
    """Offsets into the bytes; alignment counts from the end of the encapsulation header."""

    def __init__(self, data: bytes):
        if len(data) < HEADER or data[:2] != CDR_LE[:2]:
            raise MalformedMessage('not little-endian CDR')
        self.data, self.end, self.pos = data, len(data), HEADER

    def align(self, n: int) -> None:
        self.skip(-(self.pos - HEADER) % n)

    def u32(self) -> int:
        self.align(4)
        self._need(4)
        (value,) = U32.unpack_from(self.data, self.pos)
        self.pos += 4
        return value

    def skip(self, size: int) -> None:
        self.pos += size
        if self.pos > self.end:
            raise MalformedMessage(f'cut short: {self.pos - self.end} bytes missing')

    def string(self) -> str:
        size = self.u32()
        start = self.pos
        self.skip(size)
        if size == 0 or self.data[self.pos - 1] != 0:
            raise MalformedMessage(f'the string at byte {start} is not NUL-terminated')
        return bytes(self.data[start:self.pos - 1]).decode('utf-8', errors='replace')

    def stamp(self) -> Tuple[int, int]:
        self.align(4)
        self._need(8)
        value = STAMP.unpack_from(self.data, self.pos)
        self.pos += 8
        return value

    def count(self, element_size: int) -> int:
        """Read a sequence length and check that its elements fit in what is left."""
        n = self.u32()
        if n * element_size > self.end - self.pos:
            raise MalformedMessage(f'a sequence of {n} elements at byte {self.pos} runs past the end')
        return n

    def doubles(self, n: int) -> np.ndarray:
        self.align(8)
        self._need(8 * n)
        values = np.frombuffer(self.data, dtype='<f8', count=n, offset=self.pos)
        self.pos += 8 * n
        return values

    def _need(self, size: int) -> None:
        if self.pos + size > self.end:
            raise MalformedMessage(f'cut short: {self.pos + size - self.end} bytes missing')


def quaternion_yaw(x, y, z, w):
    """Return the yaw (rad) of unit quaternions: their rotation about z, as REP-103 reads a planar pose."""
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def stamp_seconds(sec, nanosec):
    """Return builtin_interfaces/Time (sec, nanosec) in seconds, of scalars or arrays."""
    return sec + nanosec * 1e-9


def split_seconds(seconds: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Return (sec, nanosec) of builtin_interfaces/Time for each time [s]; nanosec below 1e9."""
    sec = np.floor(seconds)
    nanosec = np.minimum(np.rint((seconds - sec) * 1e9), 999_999_999)
    return sec.astype(np.int64), nanosec.astype(np.int64)


# --- nav_msgs/Path, the plan of the topic contract ------------------------------------------

def _pose_stamped_dtype(frame_bytes: int) -> np.dtype:
    """One geometry_msgs/PoseStamped that starts 8-aligned, its frame_id `frame_bytes` long with its NUL.

    Stamp, frame_id, padding to 8, position, orientation: a multiple of 8 bytes, so the next
    one starts 8-aligned too.
    """
    head = 12 + frame_bytes
    position = head + (-head % 8)
    return np.dtype({'names': ['sec', 'nanosec', 'frame_size', 'frame', 'position', 'orientation'],
                     'formats': ['<i4', '<u4', '<u4', f'S{frame_bytes}', ('<f8', 3), ('<f8', 4)],
                     'offsets': [0, 4, 8, 12, position, position + 24],
                     'itemsize': position + 56})


def encode_path(plan: Plan, frame_id: str, sec: int, nanosec: int) -> bytes:
    """Return the serialized nav_msgs/Path of the topic contract.

    Stamped (sec, nanosec) in frame_id, each pose in frame_id stamped with its reference time,
    yaw as a quaternion about z.
    """
    out = Writer()
    out.header(sec, nanosec, frame_id)
    n = len(plan.times)
    out.pack('I', n, alignment=4)
    if not n:
        return bytes(out.buf)
    frame = frame_id.encode('utf-8') + b'\x00'
    pose_sec, pose_nanosec = split_seconds(np.asarray(plan.times, dtype=float))
    half = 0.5 * np.asarray(plan.poses[:, 2], dtype=float)
    qz, qw = np.sin(half), np.cos(half)
    # The first pose may start 4 bytes off 8; after it, every pose starts 8-aligned.
    out.header(int(pose_sec[0]), int(pose_nanosec[0]), frame_id)
    out.pack('7d', plan.poses[0, 0], plan.poses[0, 1], 0.0, 0.0, 0.0, qz[0], qw[0], alignment=8)
    rest = np.zeros(n - 1, dtype=_pose_stamped_dtype(len(frame)))
    rest['sec'], rest['nanosec'] = pose_sec[1:], pose_nanosec[1:]
    rest['frame_size'], rest['frame'] = len(frame), frame
    rest['position'][:, :2] = plan.poses[1:, :2]
    rest['orientation'][:, 2], rest['orientation'][:, 3] = qz[1:], qw[1:]
    out.buf += rest.tobytes()
    return bytes(out.buf)


def decode_path(data: bytes) -> Tuple[str, np.ndarray, np.ndarray]:
    """Return the frame_id, the pose times (M,) [s] and poses (M, 3) [x, y, yaw] of a serialized nav_msgs/Path.

    Poses after the first that all carry its frame_id's length (every Path of this stack) are
    read as one numpy record array; others pose by pose. MalformedMessage when the bytes are
    not a Path.
    """
    r = Reader(data)
    r.stamp()
    frame_id = r.string()
    n = r.count(36)
    times = np.empty(n)
    poses = np.empty((n, 7))
    for k in range(n):
        times[k] = stamp_seconds(*r.stamp())
        frame_bytes = r.u32()
        r.skip(frame_bytes)
        poses[k] = r.doubles(7)
        if k == 0 and n > 1 and _read_uniform_rest(r, frame_bytes, times[1:], poses[1:]):
            break
    yaw = quaternion_yaw(poses[:, 3], poses[:, 4], poses[:, 5], poses[:, 6])
    return frame_id, times, np.column_stack([poses[:, :2], yaw])


def _read_uniform_rest(r: Reader, frame_bytes: int, times: np.ndarray, poses: np.ndarray) -> bool:
    """Read the poses after the first as one record array, if each has a frame_id of `frame_bytes`.

    Fills times and poses [x, y, z, qx, qy, qz, qw] and returns True; False (nothing read) where
    the bytes do not hold such records.
    """
    record = _pose_stamped_dtype(frame_bytes)
    if r.pos + len(times) * record.itemsize > r.end:
        return False
    records = np.frombuffer(r.data, record, count=len(times), offset=r.pos)
    if not np.all(records['frame_size'] == frame_bytes):
        return False
    times[:] = stamp_seconds(records['sec'], records['nanosec'])
    poses[:, :3], poses[:, 3:] = records['position'], records['orientation']
    return True


# --- nav_msgs/Odometry ------------------------------------------------------------------------

class OdometryReading(NamedTuple):
    stamp: float            # s, header.stamp
    frame_id: str
    child_frame_id: str
    x: float                # m, pose of child_frame_id in frame_id
    y: float
    yaw: float              # rad
    speed: float            # m/s, twist.linear.x (in child_frame_id)
    yaw_rate: float         # rad/s, twist.angular.z

    def state(self) -> np.ndarray:
        """Return the bicycle-model state [x, y, v, theta]."""
        return np.array([self.x, self.y, self.speed, self.yaw])


def decode_odometry(data: bytes) -> OdometryReading:
    """Return what the nodes use of a serialized nav_msgs/Odometry; MalformedMessage when it is none."""
    r = Reader(data)
    stamp = stamp_seconds(*r.stamp())
    frame_id = r.string()
    child_frame_id = r.string()
    x, y, _, qx, qy, qz, qw = r.doubles(7)
    r.doubles(36)                              # pose covariance
    linear_x, _, _, _, _, angular_z = r.doubles(6)
    r.doubles(36)                              # twist covariance
    yaw = float(quaternion_yaw(qx, qy, qz, qw))
    return OdometryReading(stamp, frame_id, child_frame_id, float(x), float(y), yaw, float(linear_x), float(angular_z))


_ZERO_COVARIANCE = bytes(36 * 8)


def encode_odometry(sec: int, nanosec: int, frame_id: str, child_frame_id: str, x: float, y: float, yaw: float,
                    speed: float, yaw_rate: float) -> bytes:
    """Return a serialized planar nav_msgs/Odometry: pose (x, y, yaw), twist (speed, yaw_rate), covariances 0."""
    out = Writer()
    out.header(sec, nanosec, frame_id)
    out.string(child_frame_id)
    out.pack('7d', x, y, 0.0, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2), alignment=8)
    out.buf += _ZERO_COVARIANCE
    out.pack('6d', speed, 0.0, 0.0, 0.0, 0.0, yaw_rate, alignment=8)
    out.buf += _ZERO_COVARIANCE
    return bytes(out.buf)


_ZERO_3X3 = bytes(9 * 8)


def encode_imu(sec: int, nanosec: int, frame_id: str, yaw: float, yaw_rate: float, accel_x: float, accel_y: float,
               accel_z: float) -> bytes:
    """Return a serialized sensor_msgs/Imu of a planar car: heading, yaw rate, acceleration; covariances 0."""
    out = Writer()
    out.header(sec, nanosec, frame_id)
    out.pack('4d', 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2), alignment=8)
    out.buf += _ZERO_3X3
    out.pack('3d', 0.0, 0.0, yaw_rate, alignment=8)
    out.buf += _ZERO_3X3
    out.pack('3d', accel_x, accel_y, accel_z, alignment=8)
    out.buf += _ZERO_3X3
    return bytes(out.buf)



# --- geometry_msgs/PolygonInstanceStamped -----------------------------------------------------

def encode_polygon_instance(polygon_id: int, vertices: np.ndarray, sec: int, nanosec: int,
                            frame_id: str) -> bytes:
    """Return a serialized geometry_msgs/PolygonInstanceStamped of vertices (N, 2), z = 0."""
    out = Writer()
    out.header(sec, nanosec, frame_id)
    points = np.zeros((len(vertices), 3), dtype='<f4')
    points[:, :2] = vertices
    out.pack('I', len(points), alignment=4)
    out.array(points, alignment=4)
    out.pack('q', int(polygon_id), alignment=8)
    return bytes(out.buf)
