"""A laser scan as the cores see it: what the simulator's LiDAR makes and perception takes."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LaserScanData:
    """The fields of a sensor_msgs/LaserScan the cores use; `stamp` in seconds."""

    stamp: float
    frame_id: str
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: np.ndarray
    intensities_length: int = 0

    @property
    def bearings(self) -> np.ndarray:
        return self.angle_min + self.angle_increment * np.arange(len(self.ranges))

    @property
    def full_circle(self) -> bool:
        """True when the beams go all the way round, so the first and last beams are neighbours."""
        return len(self.ranges) * self.angle_increment >= 2 * math.pi - 0.5 * self.angle_increment
