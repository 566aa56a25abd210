"""The `obstacles/tracks` topic's sensor_msgs/PointCloud2, straight to and from its CDR bytes.

Perception publishes, once per scan and stamped like that scan's `obstacles`, one row per
published obstacle id it has a velocity estimate for: the id, the tracked centroid, the
velocity, its covariance and whether it judges the obstacle moving (the topic contract in
docs/design.md). A PointCloud2 is a table of named fields, so RViz, rosbag tools and any
language read it without a custom message; these functions write and read it as one numpy
record array, with no Python object per row. No rclpy here.
"""
from __future__ import annotations

from typing import NamedTuple, Tuple

import numpy as np

from nmpcb_common.cdr import MalformedMessage, Reader, Writer

# sensor_msgs/PointField datatypes.
UINT8, UINT32, FLOAT32 = 2, 6, 7
_NUMPY_OF = {1: 'i1', UINT8: 'u1', 3: '<i2', 4: '<u2', 5: '<i4', UINT32: '<u4', FLOAT32: '<f4', 8: '<f8'}
# One row of the topic contract, padded to a multiple of 4 bytes so rows stay aligned.
ROW = np.dtype({'names': ['id', 'x', 'y', 'vx', 'vy', 'var_vx', 'cov_vxvy', 'var_vy', 'moving'],
                'formats': ['<u4', '<f4', '<f4', '<f4', '<f4', '<f4', '<f4', '<f4', 'u1'],
                'offsets': [0, 4, 8, 12, 16, 20, 24, 28, 32], 'itemsize': 36})
_DATATYPE = {'<u4': UINT32, '<f4': FLOAT32, '|u1': UINT8}
FIELDS = tuple((name, ROW.fields[name][1], _DATATYPE[ROW.fields[name][0].str]) for name in ROW.names)


class ObstacleTracks(NamedTuple):
    """Velocity estimates of obstacles, by their marker id on `obstacles`, in odom."""

    ids: np.ndarray             # (n,) marker ids
    positions: np.ndarray       # (n, 2) tracked centroids [m]
    velocities: np.ndarray      # (n, 2) [m/s]
    covariances: np.ndarray     # (n, 2, 2) of the velocities [m^2/s^2]
    moving: np.ndarray          # (n,) bool: judged moving (absent or False: static)
    stamp: Tuple[int, int] = (0, 0)   # (sec, nanosec): the scan's, as on its `obstacles`
    frame_id: str = ''

    @staticmethod
    def empty() -> 'ObstacleTracks':
        return ObstacleTracks(np.zeros(0, dtype=int), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2)),
                              np.zeros(0, dtype=bool))


def encode_tracks(tracks: ObstacleTracks, sec: int, nanosec: int, frame_id: str) -> bytes:
    """Return the serialized `obstacles/tracks` PointCloud2: one dense, little-endian row per track."""
    rows = np.zeros(len(tracks.ids), dtype=ROW)
    rows['id'] = tracks.ids
    rows['x'], rows['y'] = tracks.positions.T
    rows['vx'], rows['vy'] = tracks.velocities.T
    rows['var_vx'] = tracks.covariances[:, 0, 0]
    rows['cov_vxvy'] = tracks.covariances[:, 0, 1]
    rows['var_vy'] = tracks.covariances[:, 1, 1]
    rows['moving'] = tracks.moving
    out = Writer()
    out.header(sec, nanosec, frame_id)
    out.pack('II', 1, len(rows), alignment=4)          # height, width
    out.pack('I', len(FIELDS), alignment=4)
    for name, offset, datatype in FIELDS:
        out.string(name)
        out.pack('I', offset, alignment=4)
        out.pack('B', datatype, alignment=1)
        out.pack('I', 1, alignment=4)                  # count
    out.pack('?', False, alignment=1)                  # is_bigendian
    out.pack('III', ROW.itemsize, ROW.itemsize * len(rows), ROW.itemsize * len(rows), alignment=4)
    out.buf += rows.tobytes()
    out.pack('?', True, alignment=1)                   # is_dense
    return bytes(out.buf)


def _u8(r: Reader) -> int:
    r.skip(1)
    return r.data[r.pos - 1]


def decode_tracks(data: bytes) -> ObstacleTracks:
    """Return the tracks of a serialized `obstacles/tracks` PointCloud2.

    The rows are read by the fields the message names (any order or padding), as one record
    array. MalformedMessage where the bytes are no such cloud: a field missing, big-endian,
    rows that overrun the data.
    """
    r = Reader(data)
    stamp = r.stamp()
    frame_id = r.string()
    height, width = r.u32(), r.u32()
    names, formats, offsets = [], [], []
    for _ in range(r.count(9)):
        names.append(r.string())
        offsets.append(r.u32())
        datatype = _u8(r)
        if r.u32() != 1 or datatype not in _NUMPY_OF:
            raise MalformedMessage(f'field {names[-1]!r} is not one scalar of a known type')
        formats.append(_NUMPY_OF[datatype])
    if _u8(r):
        raise MalformedMessage('a big-endian cloud')
    point_step, _ = r.u32(), r.u32()
    size = r.count(1)
    missing = set(ROW.names) - set(names)
    if missing:
        raise MalformedMessage(f'fields missing: {sorted(missing)}')
    n = height * width
    if n * point_step > size or any(o + np.dtype(f).itemsize > point_step for o, f in zip(offsets, formats)):
        raise MalformedMessage('rows run past the data or their step')
    rows = np.frombuffer(r.data, np.dtype({'names': names, 'formats': formats, 'offsets': offsets,
                                           'itemsize': point_step}), count=n, offset=r.pos)
    covariances = np.empty((n, 2, 2))
    covariances[:, 0, 0] = rows['var_vx']
    covariances[:, 0, 1] = covariances[:, 1, 0] = rows['cov_vxvy']
    covariances[:, 1, 1] = rows['var_vy']
    return ObstacleTracks(ids=rows['id'].astype(np.int64), positions=np.column_stack([rows['x'], rows['y']]),
                          velocities=np.column_stack([rows['vx'], rows['vy']]), covariances=covariances,
                          moving=rows['moving'] != 0, stamp=stamp, frame_id=frame_id)
