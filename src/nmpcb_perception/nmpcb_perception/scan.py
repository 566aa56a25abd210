"""A laser scan's sanity checks and the REP-117 classification of its beams."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Optional

import numpy as np

from nmpcb_common.scan import LaserScanData

# Why a whole scan is refused (diagnostics keys, `rejected_<reason>`).
EMPTY = 'empty_ranges'
INTENSITIES_MISMATCH = 'intensities_length_mismatch'
BAD_INCREMENT = 'non_positive_angle_increment'
BAD_GEOMETRY = 'non_finite_angles'
BAD_LIMITS = 'bad_range_limits'
WRONG_FRAME = 'wrong_frame'

# Why a single beam is dropped (diagnostics keys, `dropped_<reason>`).
DROP_NAN = 'nan'
DROP_POS_INF = 'no_return'          # +Inf: nothing within range_max (free space, REP-117)
DROP_NEG_INF = 'too_close'          # -Inf: closer than range_min
DROP_BELOW_MIN = 'below_range_min'  # includes zero and negative readings
DROP_ABOVE_MAX = 'above_range_max'


def normalise_frame(frame_id: str) -> str:
    """tf2 ignores a leading slash (ROS 1 bags write '/laser')."""
    return frame_id.lstrip('/')


def scan_problem(scan: LaserScanData, laser_frame: str) -> Optional[str]:
    """Return the reason this scan cannot be used at all, or None."""
    if normalise_frame(scan.frame_id) != normalise_frame(laser_frame):
        return WRONG_FRAME
    if len(scan.ranges) == 0:
        return EMPTY
    if scan.intensities_length not in (0, len(scan.ranges)):
        return INTENSITIES_MISMATCH
    if not (math.isfinite(scan.angle_min) and math.isfinite(scan.angle_increment)):
        return BAD_GEOMETRY
    if not scan.angle_increment > 0:
        return BAD_INCREMENT
    if not (math.isfinite(scan.range_min) and math.isfinite(scan.range_max)
            and 0 <= scan.range_min < scan.range_max):
        return BAD_LIMITS
    return None


@dataclass(frozen=True)
class BeamClasses:
    ranges: np.ndarray      # (B,) float64
    valid: np.ndarray       # (B,) bool: a return within [range_min, range_max]
    no_return: np.ndarray   # (B,) bool: +Inf, the beam saw free space up to range_max
    dropped: Dict[str, int]


def classify_beams(scan: LaserScanData) -> BeamClasses:
    r = np.asarray(scan.ranges, dtype=float)
    # NaN fails both comparisons; +Inf and -Inf fail one each, counted apart.
    valid = (r >= scan.range_min) & (r <= scan.range_max)
    pos_inf = r == math.inf
    neg_inf = int(np.count_nonzero(r == -math.inf))
    n_pos_inf = int(np.count_nonzero(pos_inf))
    below = int(np.count_nonzero(r < scan.range_min)) - neg_inf
    above = int(np.count_nonzero(r > scan.range_max)) - n_pos_inf
    nan = len(r) - int(np.count_nonzero(valid)) - below - above - neg_inf - n_pos_inf
    dropped = {DROP_NAN: nan, DROP_POS_INF: n_pos_inf, DROP_NEG_INF: neg_inf, DROP_BELOW_MIN: below,
               DROP_ABOVE_MAX: above}
    return BeamClasses(ranges=r, valid=valid, no_return=pos_inf, dropped=dropped)
