"""A short history of odometry poses, to know where the robot was when a scan was taken."""
from __future__ import annotations

import bisect
import math
from typing import List, Optional, Tuple

import numpy as np

from nmpcb_common.geometry import wrap_angle

# Why no pose could be given (diagnostics keys, `rejected_<reason>`).
NO_ODOMETRY = 'no_odometry'
OLDER_THAN_ODOMETRY = 'scan_older_than_odometry'
NEWER_THAN_ODOMETRY = 'scan_newer_than_odometry'

# Why an odometry message was not buffered (diagnostics keys, `odom_<reason>`).
ODOM_NON_FINITE = 'non_finite'
ODOM_OUT_OF_ORDER = 'out_of_order'
ODOM_TIME_JUMPED_BACK = 'time_jumped_back'


class PoseBuffer:
    """Odometry poses (x, y, yaw of base_link in odom) over the last `duration` seconds."""

    def __init__(self, duration: float, max_extrapolation: float):
        self.duration = duration
        self.max_extrapolation = max_extrapolation
        self._samples: List[Tuple[float, float, float, float]] = []
        self._stamps: List[float] = []

    def __len__(self) -> int:
        return len(self._samples)

    def clear(self) -> None:
        self._samples.clear()
        self._stamps.clear()

    def add(self, stamp: float, x: float, y: float, yaw: float) -> Optional[str]:
        """Buffer one pose; returns why it was refused, or None.

        Time going back by more than the buffer (a bag restarted, a sim reset) starts the buffer
        afresh.
        """
        if not all(math.isfinite(v) for v in (stamp, x, y, yaw)):
            return ODOM_NON_FINITE
        if self._samples and stamp <= self._samples[-1][0]:
            if stamp < self._samples[-1][0] - self.duration:
                self.clear()
                self._append(stamp, x, y, yaw)
                return ODOM_TIME_JUMPED_BACK
            return ODOM_OUT_OF_ORDER
        self._append(stamp, x, y, yaw)
        # Forget what is older than the buffer, keeping two samples to interpolate between.
        stale = bisect.bisect_left(self._stamps, stamp - self.duration)
        stale = min(stale, len(self._samples) - 2)
        if stale > 0:
            del self._samples[:stale]
            del self._stamps[:stale]
        return None

    def _append(self, stamp: float, x: float, y: float, yaw: float) -> None:
        self._samples.append((stamp, x, y, yaw))
        self._stamps.append(stamp)

    def pose_at(self, stamp: float) -> Tuple[Optional[np.ndarray], Optional[str]]:
        """(pose [x, y, yaw], None), or (None, reason) when the buffer cannot say."""
        if not self._samples:
            return None, NO_ODOMETRY
        if stamp < self._samples[0][0]:
            return None, OLDER_THAN_ODOMETRY
        if stamp > self._samples[-1][0] + self.max_extrapolation:
            return None, NEWER_THAN_ODOMETRY
        if len(self._samples) == 1:
            return np.array(self._samples[-1][1:]), None
        # The two samples around the stamp, or the last two when it is a little past them
        # (then their motion is continued).
        after = min(bisect.bisect_left(self._stamps, stamp), len(self._samples) - 1)
        after = max(after, 1)
        t0, x0, y0, yaw0 = self._samples[after - 1]
        t1, x1, y1, yaw1 = self._samples[after]
        f = (stamp - t0) / (t1 - t0)
        yaw = yaw0 + f * float(wrap_angle(yaw1 - yaw0))
        return np.array([x0 + f * (x1 - x0), y0 + f * (y1 - y0), float(wrap_angle(yaw))]), None


def compose(pose: np.ndarray, offset: Tuple[float, float, float]) -> np.ndarray:
    """Return the pose `offset` (x, y, yaw) given in the frame of `pose`, expressed in pose's parent."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([pose[0] + c * offset[0] - s * offset[1], pose[1] + s * offset[0] + c * offset[1],
                     float(wrap_angle(pose[2] + offset[2]))])
