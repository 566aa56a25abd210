"""What makes the simulated car less kind than the model: the errors a real car and its sensors have.

Each perturbation is one parameter of `PerturbationParams`, off at its default, so that a config
without a profile simulates the kind car bit for bit. The simulator (`world.Simulator`: actuators,
command latency, odometry) and the LiDAR (`lidar.Lidar`: mounting, mixed pixels, scan stamps)
call the functions here; the node and the in-process closed loop both run those two, so a
profile (config/profiles/) means the same in the graph and in `bench tables`. Range noise and
dropouts are the LiDAR's own parameters (`lidar.noise_std`, `lidar.dropout_prob`).

The stochastic ones (mixed pixels, stamp jitter) draw from the LiDAR's seeded generator, and
only when they are on: a scan without them draws what it always drew.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nmpcb_common.geometry import wrap_angle
from nmpcb_common.params import param
from nmpcb_common.vehicle import lag_closes


@dataclass(frozen=True)
class PerturbationParams:
    lidar_mount_error_x: float = param(0.0, 'm', 'true LiDAR position minus the configured one, along base_link x '
                                       '(scans are cast from the true mounting; tf and the config say the nominal)')
    lidar_mount_error_y: float = param(0.0, 'm', 'true LiDAR position minus the configured one, along base_link y')
    lidar_mount_error_yaw: float = param(0.0, 'rad', 'true LiDAR heading minus the configured one')
    mixed_pixel_prob: float = param(0.0, '', 'probability that the farther beam of a depth edge returns a '
                                    'depth between the two (a mixed pixel)')
    mixed_pixel_min_jump: float = param(0.3, 'm', 'difference of neighbouring returns that makes a depth edge')
    odom_scale_error: float = param(0.0, '', 'relative error of the odometry distance and speed '
                                    '(0.02: it reports 2 % more than the car drove)')
    odom_yaw_rate_bias: float = param(0.0, 'rad/s', 'added to the yaw rate the odometry integrates and reports')
    odom_lateral_slip: float = param(0.0, 's', 'sideways slip speed per m/s^2 of lateral acceleration the tyres '
                                     'make and the odometry does not see: it drifts towards the inside of turns')
    speed_time_constant: float = param(0.0, 's', 'first-order lag of the speed behind the command, within the '
                                       'acceleration limit (0: none)')
    steer_backlash: float = param(0.0, 'rad', 'play between the steering servo and the wheels: after a reversal '
                                  'the wheels stand until the servo has travelled this far')
    command_latency: float = param(0.0, 's', 'a command takes effect this long after it reaches the driver '
                                   '(the watchdog too sees it then)')
    scan_stamp_offset: float = param(0.0, 's', "added to every scan's stamp against the odometry clock")
    scan_stamp_jitter: float = param(0.0, 's', "standard deviation of the Gaussian error of each scan's stamp")

    def __post_init__(self):
        if not 0.0 <= self.mixed_pixel_prob <= 1.0 or self.mixed_pixel_min_jump <= 0.0:
            raise ValueError('mixed_pixel_prob must lie within [0, 1] and mixed_pixel_min_jump be positive')
        if self.odom_scale_error <= -1.0:
            raise ValueError('odom_scale_error must be above -1 (the odometry would run backwards)')
        if min(self.speed_time_constant, self.steer_backlash, self.command_latency, self.scan_stamp_jitter) < 0.0:
            raise ValueError('speed_time_constant, steer_backlash, command_latency and scan_stamp_jitter '
                             'must not be negative')


def lagged_accel(speed: float, target: float, dt: float, time_constant: float, max_accel: float) -> float:
    """Return the acceleration over one step of dt that takes the speed towards `target`.

    A first-order lag: the exact step of dv/dt = (target - v) / time_constant, so a step reaches
    1 - 1/e (63 %) of its size after one time constant; within +-max_accel. With no time
    constant the speed reaches the target in the step (the kind car's response).
    """
    return float(np.clip((target - speed) * lag_closes(dt, time_constant) / dt, -max_accel, max_accel))


def through_backlash(wheel: float, servo: float, backlash: float) -> float:
    """Return the wheel angle for a servo angle, through `backlash` of play.

    The wheels move only when the servo pushes them: they stay within half the play either
    side of it, where they are if they already are.
    """
    half = backlash / 2.0
    return min(max(wheel, servo - half), servo + half)


def dead_reckon(pose: np.ndarray, speed: float, yaw_rate: float, dt: float, p: PerturbationParams) -> np.ndarray:
    """Return the odometry's pose [x, y, theta] after one step of dt of the true car.

    `speed` and `yaw_rate` are the car's true ones over the step; the odometry integrates them
    with its errors, the step as `vehicle.bicycle_step` makes it (explicit Euler), so that
    with no errors it is the true pose, to the bit.
    """
    x, y, theta = (float(s) for s in pose)
    measured = (1.0 + p.odom_scale_error) * speed
    # The tyres slip outwards under lateral acceleration; the odometry, which assumes they
    # do not, puts the car that much further inside the turn.
    inwards = p.odom_lateral_slip * speed * yaw_rate
    cos, sin = math.cos(theta), math.sin(theta)
    return np.array([x + measured * cos * dt - inwards * sin * dt,
                     y + measured * sin * dt + inwards * cos * dt,
                     float(wrap_angle(theta + (yaw_rate + p.odom_yaw_rate_bias) * dt))])


def mix_depth_edges(ranges: np.ndarray, probability: float, min_jump: float, rng: np.random.Generator) -> np.ndarray:
    """Return the ranges with mixed pixels at depth edges.

    Where two neighbouring beams both return and differ by more than `min_jump`, with
    `probability` the farther one returns a depth drawn uniformly between the two: its spot fell
    partly on either surface. Draws nothing when the probability is 0.
    """
    if probability == 0.0:
        return ranges
    near, far = ranges[:-1], ranges[1:]
    with np.errstate(invalid='ignore'):
        edge = np.isfinite(near) & np.isfinite(far) & (np.abs(far - near) > min_jump)
    pairs = np.flatnonzero(edge & (rng.random(edge.size) < probability))
    mixed = ranges.copy()
    farther = np.where(ranges[pairs] > ranges[pairs + 1], pairs, pairs + 1)
    nearer_range = np.minimum(ranges[pairs], ranges[pairs + 1])
    mixed[farther] = nearer_range + rng.random(pairs.size) * np.abs(ranges[pairs] - ranges[pairs + 1])
    return mixed


def perturbed_stamp(stamp: float, p: PerturbationParams, rng: np.random.Generator) -> float:
    """Return the stamp a scan taken at `stamp` carries: offset and jittered against the odometry clock."""
    jitter = rng.normal(0.0, p.scan_stamp_jitter) if p.scan_stamp_jitter > 0.0 else 0.0
    return stamp + p.scan_stamp_offset + jitter
