"""The obstacles/tracks PointCloud2 as bytes: what rclpy reads, and back."""
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2, PointField

from nmpcb_common.cdr import MalformedMessage
from nmpcb_common.tracks_cdr import ROW, ObstacleTracks, decode_tracks, encode_tracks

# sensor_msgs/PointField datatype -> numpy, as sensor_msgs_py.point_cloud2 maps them.
NUMPY_OF = {PointField.INT8: 'i1', PointField.UINT8: 'u1', PointField.INT16: 'i2', PointField.UINT16: 'u2',
            PointField.INT32: 'i4', PointField.UINT32: 'u4', PointField.FLOAT32: 'f4', PointField.FLOAT64: 'f8'}


def some_tracks(n=5, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, 2, 2))
    return ObstacleTracks(ids=rng.integers(0, 2**31, n), positions=rng.normal(size=(n, 2)) * 10,
                          velocities=rng.normal(size=(n, 2)), covariances=a @ a.transpose(0, 2, 1),
                          moving=rng.random(n) < 0.5)


def f4(values):
    return np.asarray(values, dtype=np.float32)


def read_points(msg: PointCloud2) -> np.ndarray:
    """Read a cloud's rows by its fields, the way sensor_msgs_py.point_cloud2.read_points does."""
    dtype = np.dtype({'names': [f.name for f in msg.fields], 'formats': [NUMPY_OF[f.datatype] for f in msg.fields],
                      'offsets': [f.offset for f in msg.fields], 'itemsize': msg.point_step})
    return np.frombuffer(bytes(msg.data), dtype, count=msg.width * msg.height)


@pytest.mark.parametrize('n', [0, 1, 7])
def test_rclpy_reads_the_bytes_as_the_contract_says_and_the_decoder_gives_them_back(n):
    tracks = some_tracks(n)
    data = encode_tracks(tracks, 12, 345, 'odom')
    msg = deserialize_message(data, PointCloud2)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (12, 345, 'odom')
    assert (msg.height, msg.width, msg.is_dense, msg.is_bigendian) == (1, n, True, False)
    assert [(f.name, f.datatype, f.count) for f in msg.fields] == [
        ('id', PointField.UINT32, 1), ('x', PointField.FLOAT32, 1), ('y', PointField.FLOAT32, 1),
        ('vx', PointField.FLOAT32, 1), ('vy', PointField.FLOAT32, 1), ('var_vx', PointField.FLOAT32, 1),
        ('cov_vxvy', PointField.FLOAT32, 1), ('var_vy', PointField.FLOAT32, 1), ('moving', PointField.UINT8, 1)]
    assert msg.row_step == msg.point_step * n and len(msg.data) == msg.row_step
    rows = read_points(msg)
    assert np.array_equal(rows['id'], tracks.ids)
    assert np.array_equal(rows['x'], f4(tracks.positions[:, 0]))
    assert np.array_equal(rows['vy'], f4(tracks.velocities[:, 1]))
    assert np.array_equal(rows['cov_vxvy'], f4(tracks.covariances[:, 0, 1]))
    assert np.array_equal(rows['moving'].astype(bool), tracks.moving)

    decoded = decode_tracks(data)
    assert decoded.stamp == (12, 345) and decoded.frame_id == 'odom'
    assert np.array_equal(decoded.ids, tracks.ids) and np.array_equal(decoded.moving, tracks.moving)
    for name in ('positions', 'velocities', 'covariances'):
        assert np.array_equal(getattr(decoded, name), f4(getattr(tracks, name))), name
    # rclpy's own serialization of the same message decodes to the same tracks.
    again = decode_tracks(serialize_message(msg))
    assert np.array_equal(again.covariances, decoded.covariances) and np.array_equal(again.ids, decoded.ids)


def test_a_cloud_with_the_fields_in_another_layout_is_read_by_name():
    tracks = some_tracks(3)
    msg = deserialize_message(encode_tracks(tracks, 0, 0, 'odom'), PointCloud2)
    rows = read_points(msg)
    order = list(reversed(ROW.names))
    packed = np.zeros(3, dtype=np.dtype({'names': order, 'formats': [ROW.fields[k][0] for k in order]}))
    for name in order:
        packed[name] = rows[name]
    offsets = {name: packed.dtype.fields[name][1] for name in order}
    msg.fields = sorted(msg.fields, key=lambda f: offsets[f.name])
    for f in msg.fields:
        f.offset = offsets[f.name]
    msg.point_step = packed.dtype.itemsize
    msg.row_step = msg.point_step * 3
    msg.data = packed.tobytes()
    decoded = decode_tracks(serialize_message(msg))
    assert np.array_equal(decoded.ids, tracks.ids)
    assert np.allclose(decoded.velocities, tracks.velocities, atol=1e-6)


def test_damaged_bytes_are_malformed_never_a_crash():
    data = encode_tracks(some_tracks(4), 1, 2, 'odom')
    for cut in (3, 20, 60, len(data) - 40):
        with pytest.raises(MalformedMessage):
            decode_tracks(data[:cut])
    msg = deserialize_message(data, PointCloud2)
    msg.fields = [f for f in msg.fields if f.name != 'vx']
    with pytest.raises(MalformedMessage, match='vx'):
        decode_tracks(serialize_message(msg))
    msg = deserialize_message(data, PointCloud2)
    msg.width = 1000
    with pytest.raises(MalformedMessage):
        decode_tracks(serialize_message(msg))
