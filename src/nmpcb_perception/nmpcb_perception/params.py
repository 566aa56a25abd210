"""Every tunable of the perception pipeline, in SI units, with the defaults the node declares."""
from __future__ import annotations

import math
from dataclasses import dataclass

from nmpcb_common.params import param
from nmpcb_perception.tracking import TrackingParams


@dataclass(frozen=True)
class PerceptionParams:
    # Frames and mounting. tf2 is not available everywhere, so base_link -> laser is a parameter.
    laser_frame: str = param('laser', '', 'frame_id a scan must carry; other scans are rejected')
    odom_frame: str = param('odom', '', 'frame of the published polygons')
    mount_x: float = param(0.0, 'm', 'laser position in base_link')
    mount_y: float = param(0.0, 'm', 'laser position in base_link')
    mount_yaw: float = param(0.0, 'rad', 'laser heading in base_link')

    # Where each scan was taken.
    fixed_sensor: bool = param(False, '',
                               'ignore odometry: base_link stays at the odom origin (fixed sensor, bag without '
                               'odometry)')
    odom_buffer_duration: float = param(2.0, 's', 'odometry kept to interpolate the pose at a scan stamp')
    max_pose_extrapolation: float = param(0.05, 's',
                                          'how much newer than the newest odometry a scan may be (its pose '
                                          'extrapolated); newer scans wait')
    odom_queue_depth: int = param(100, '', 'odometry messages held for the next scan (they are taken at each scan): '
                                  'at least the odometry rate times the longest time between two scans')
    odom_wait_period: float = param(0.01, 's', 'a scan newer than the newest odometry (beyond max_pose_extrapolation) '
                                    'looks again this often for the odometry that covers it, until the next scan')

    # Sensor model.
    range_noise: float = param(0.05, 'm',
                               'width of the band the returns of a flat surface fall in: polygons are this thick and '
                               'every return lies within it of its polygon (compare the diagnostic '
                               'range_noise_measured_m: the noise across surfaces the scans show)')
    noise_smoothing: float = param(5.0, '', 'measurements over which the measured noise across surfaces (a '
                                   'diagnostic) is averaged, exponentially')
    noise_interval: int = param(10, '', 'the noise across surfaces (a diagnostic) is measured on one scan in this '
                                'many')

    # Segmentation (adaptive breakpoint, Borges & Aldon) and split-and-merge.
    breakpoint_distance: float = param(0.1, 'm',
                                       'gap between neighbouring returns that always separates objects, at range 0')
    breakpoint_min_incidence: float = param(math.radians(10.0), 'rad',
                                            'shallowest beam-to-surface angle at which a surface stays one object; the'
                                            ' gap threshold grows with range from it')
    breakpoint_max_skipped_beams: int = param(2, '',
                                              'most neighbouring beams without a valid return that one object may span'
                                              ' (dropouts)')

    # Persistence.
    persistence_time: float = param(5.0, 's',
                                    'how long an obstacle is kept after it was last seen (out of view or occluded)')
    persistence_radius: float = param(10.0, 'm', 'remembered obstacles farther than this from the robot are forgotten')
    min_remembered_returns: int = param(3, '',
                                        'an obstacle out of view is remembered only while at least this many of its '
                                        'returns are (lone returns are often mixed pixels at depth edges)')
    reobserve_distance: float = param(0.1, 'm',
                                      'a remembered surface within this of a new return is the same surface (replaced)')

    # Output.
    max_polygons: int = param(64, '', "most polygons published per scan, nearest to the car's footprint first")
    marker_line_width: float = param(0.05, 'm', 'LINE_STRIP width for RViz')

    # Moving obstacles (nmpcb_perception.tracking): tracking.* parameters.
    tracking: TrackingParams = TrackingParams()

    def __post_init__(self):
        positive = ('range_noise', 'breakpoint_distance', 'breakpoint_min_incidence',
                    'odom_buffer_duration', 'odom_wait_period', 'reobserve_distance', 'marker_line_width')
        if self.noise_smoothing < 1:
            raise ValueError('noise_smoothing must be >= 1')
        if self.noise_interval < 1:
            raise ValueError('noise_interval must be >= 1')
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f'{name} must be positive, got {getattr(self, name)}')
        for name in ('max_pose_extrapolation', 'persistence_time', 'persistence_radius'):
            if not getattr(self, name) >= 0:
                raise ValueError(f'{name} must be >= 0, got {getattr(self, name)}')
        if not self.breakpoint_min_incidence < math.pi / 2:
            raise ValueError('breakpoint_min_incidence must be below pi/2')
        if self.min_remembered_returns < 1:
            raise ValueError('min_remembered_returns must be >= 1')
        if self.breakpoint_max_skipped_beams < 0:
            raise ValueError('breakpoint_max_skipped_beams must be >= 0')
        if self.odom_queue_depth < 1:
            raise ValueError(f'odom_queue_depth must be >= 1, got {self.odom_queue_depth}')
        if self.max_polygons < 0:
            raise ValueError(f'max_polygons must be >= 0, got {self.max_polygons}')
        if not all(math.isfinite(v) for v in (self.mount_x, self.mount_y, self.mount_yaw)):
            raise ValueError('the laser mounting pose must be finite')
