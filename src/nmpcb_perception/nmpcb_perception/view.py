"""One scan's returns and straight pieces, laid out for lookups by bearing.

Everything is in the laser frame of that scan (sensor at the origin).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nmpcb_perception.segmentation import breakpoint_threshold, unique_sorted


@dataclass
class ScanView:
    angle_min: float
    angle_increment: float
    full_circle: bool
    range_min: float
    range_max: float
    beam_range: np.ndarray     # (B,) the return's range; NaN where the beam has no valid return
    beam_free: np.ndarray      # (B,) range the beam saw free: its return, range_max on +Inf, else NaN
    beam_direction: np.ndarray  # (B, 2) cosine and sine of each beam's bearing
    beam_point: np.ndarray     # (B, 2) the return; NaN where none
    beam_cluster: np.ndarray   # (B,) object of the return, -1 where none
    beam_piece: np.ndarray     # (B,) a straight piece holding the return, -1 where none
    floor: float               # breakpoint floor (m)
    min_incidence: float       # breakpoint incidence limit (rad)

    @property
    def beams(self) -> int:
        return len(self.beam_range)

    def fractional_beam(self, bearing: np.ndarray) -> np.ndarray:
        """Beam index (fractional) of each bearing; NaN outside the field of view."""
        slots = 2 * math.pi / self.angle_increment
        f = np.mod(bearing - self.angle_min, 2 * math.pi) / self.angle_increment
        if self.full_circle:
            return np.mod(f, self.beams)
        f = np.where(f > slots - 0.5, f - slots, f)
        return np.where((f >= -0.5) & (f <= self.beams - 0.5), f, np.nan)

    def neighbour_gap(self, ranges: np.ndarray) -> np.ndarray:
        """Gap between returns of one surface one beam apart at these ranges."""
        return breakpoint_threshold(ranges, np.full_like(ranges, self.angle_increment), self.floor,
                                    self.min_incidence)

    def beam_windows(self, lo: np.ndarray, hi: np.ndarray):
        """Return the beams whose bearings lie within [lo, hi] (hi - lo < 2 pi), as (owner, beam) pairs."""
        rel_lo = np.mod(lo - self.angle_min, 2 * math.pi)
        rel_hi = rel_lo + (hi - lo)
        # Each window as it lies, then one turn back (a window may run past the last beam), at once.
        j0 = np.ceil(np.concatenate([rel_lo, rel_lo - 2 * math.pi]) / self.angle_increment)
        j1 = np.floor(np.concatenate([rel_hi, rel_hi - 2 * math.pi]) / self.angle_increment)
        j0 = np.maximum(j0, 0).astype(int)
        j1 = np.minimum(j1, self.beams - 1).astype(int)
        count = np.maximum(j1 - j0 + 1, 0)
        ends = count.cumsum()
        owner = (np.arange(2 * len(lo)) % len(lo)).repeat(count)
        beam = np.arange(int(ends[-1]) if len(ends) else 0) + (j0 - ends + count).repeat(count)
        if self.full_circle:
            # Both windows can name the same beam when the scan closes on itself.
            key = unique_sorted(owner * self.beams + beam)[0]
            owner, beam = key // self.beams, key % self.beams
        return owner, beam
