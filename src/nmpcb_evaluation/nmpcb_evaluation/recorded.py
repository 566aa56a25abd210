"""Recorded LiDAR (MCAP bags with sensor_msgs/LaserScan and nav_msgs/Odometry).

For tests, benchmarks and figures, read without a ROS graph.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, List, Optional, Tuple

import numpy as np
from mcap_ros2.reader import read_ros2_messages

from nmpcb_common.msgconv import quaternion_to_yaw, scan_from_msg, stamp_to_seconds
from nmpcb_common.paths import source_checkout
from nmpcb_common.scan import LaserScanData
from nmpcb_perception.pipeline import ScanResult, ScanToPolygons

SICK_BAG = 'fr079_sick_first2000.mcap'
HOKUYO_BAG = 'ccny_hokuyo_demo.mcap'


def real_lidar_dir() -> Optional[Path]:
    """Folder of the real recordings: $NMPCB_REAL_LIDAR, else the first known place that has them."""
    env = os.environ.get('NMPCB_REAL_LIDAR')
    checkout = source_checkout()
    # In a source checkout: the project's shared/ folder beside it (as CI lays it out), or data/.
    known = [checkout.parent / 'shared' / 'data' / 'real_lidar', checkout / 'data' / 'real_lidar'] if checkout else []
    for candidate in ([Path(env)] if env else []) + known:
        if (candidate / SICK_BAG).is_file():
            return candidate
    return None


@dataclass
class Recording:
    scans: List[LaserScanData]
    odom: np.ndarray          # (M, 4): stamp, x, y, yaw of base_link in odom


def load_recording(path: Path, scan_topic: str = '/scan', odom_topic: str = '/odom') -> Recording:
    scans: List[LaserScanData] = []
    odom = []
    for message in read_ros2_messages(str(path), topics=[scan_topic, odom_topic]):
        msg = message.ros_msg
        if message.channel.topic == scan_topic:
            scans.append(scan_from_msg(msg))
        else:
            pose = msg.pose.pose
            odom.append((stamp_to_seconds(msg.header.stamp), pose.position.x, pose.position.y,
                         quaternion_to_yaw(pose.orientation)))
    return Recording(scans, np.array(odom, dtype=float).reshape(-1, 4))


def replay(recording: Recording, core: ScanToPolygons) -> Iterator[Tuple[LaserScanData, ScanResult]]:
    """Feed the recording to the core in stamp order: each scan after the odometry up to it."""
    odom = recording.odom
    fed = 0
    for scan in recording.scans:
        while fed < len(odom) and odom[fed, 0] <= scan.stamp:
            core.add_odometry(*odom[fed])
            fed += 1
        yield scan, core.process(scan)
