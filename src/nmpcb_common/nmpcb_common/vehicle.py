"""The car: its dimensions and limits, the kinematic bicycle model of the paper's eq. (25).

State x = [x, y, v, theta] of the rear-axle centre (base_link), input u = [a, delta].
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Tuple

import numpy as np

from nmpcb_common.geometry import ConvexPolygon
from nmpcb_common.params import param


class CommandRejected(ValueError):
    """A command (speed, yaw rate) that a driver must not execute: non-finite or beyond the car."""


@dataclass(frozen=True)
class VehicleParams:
    wheelbase: float = param(3.0, 'm', 'rear axle to front axle')
    length: float = param(4.6, 'm', 'bumper to bumper')
    width: float = param(1.6, 'm', 'the widest part of the car')
    rear_overhang: float = param(0.8, 'm', 'rear bumper to rear axle (base_link)')
    min_speed: float = param(-1.0, 'm/s', 'reverse limit (negative or 0)')
    max_speed: float = param(4.0, 'm/s', 'forward limit')
    max_steer: float = param(0.6, 'rad', 'front-wheel steering limit, either way')
    max_accel: float = param(2.0, 'm/s^2', 'acceleration limit, braking too')

    def __post_init__(self):
        for name in ('wheelbase', 'length', 'width', 'max_steer', 'max_accel'):
            if not getattr(self, name) > 0:
                raise ValueError(f'vehicle.{name} must be positive, got {getattr(self, name)}')
        if not self.min_speed <= 0 < self.max_speed:
            raise ValueError('vehicle speed limits must satisfy min_speed <= 0 < max_speed')
        if not 0 <= self.rear_overhang < self.length:
            raise ValueError('vehicle.rear_overhang must lie within the car length')

    @property
    def min_turning_radius(self) -> float:
        return self.wheelbase / np.tan(self.max_steer)

    @property
    def braking_distance(self) -> float:
        return self.max_speed ** 2 / (2 * self.max_accel)

    @property
    def footprint_radius(self) -> float:
        """Radius around the rear-axle centre that covers the whole footprint."""
        front = self.length - self.rear_overhang
        return float(np.hypot(max(front, self.rear_overhang), self.width / 2))

    @property
    def centre_offset(self) -> float:
        """Distance (m) from the rear-axle centre forward to the centre of the footprint."""
        return self.length / 2 - self.rear_overhang

    def footprint_centre(self, x: float, y: float, theta: float) -> Tuple[float, float]:
        """Return the centre of the car's true rectangle for a rear-axle pose."""
        return x + self.centre_offset * math.cos(theta), y + self.centre_offset * math.sin(theta)

    def footprint(self, x: float, y: float, theta: float) -> ConvexPolygon:
        """Return the car's true rectangle for a rear-axle pose."""
        return ConvexPolygon.rectangle(*self.footprint_centre(x, y, theta), self.length, self.width, theta)

    def steering_for(self, speed: float, yaw_rate: float, previous: float = 0.0) -> float:
        """Steering angle delta = atan(omega L / v), clipped; held when the car barely moves."""
        if abs(speed) < 1e-3:
            return float(np.clip(previous, -self.max_steer, self.max_steer))
        return float(np.clip(np.arctan(yaw_rate * self.wheelbase / speed),
                             -self.max_steer, self.max_steer))

    def yaw_rate_for(self, speed: float, steer: float) -> float:
        return float(speed * np.tan(steer) / self.wheelbase)


# A stop behind a speed lag ends (its time) when the speed is down to this share of the speed at
# which the lag took over from the acceleration limit: it only ever nears standstill.
SETTLED = 0.01


def lag_closes(dt: float, lag: float) -> float:
    """Return the share of the gap to a held setpoint that a first-order lag of `lag` [s] closes in `dt` (1 without)."""
    return 1.0 if lag == 0 else -math.expm1(-dt / lag)


def lag_speed(speed: float, max_accel: float, lag: float) -> float:
    """Return the speed below which a stop from `speed` brakes behind the lag `lag` [s], not at the limit."""
    return min(abs(speed), lag * max_accel)


def stopping_distance(speed: float, max_accel: float, lag: float = 0.0) -> float:
    """Return the travel [m] of a full stop from `speed`.

    The speed falls at the limit, then, below lag * max_accel, behind a first-order lag of time
    constant `lag`: from there it falls linearly with the travel, to standstill after that speed
    times the lag.
    """
    w, slow = abs(speed), lag_speed(speed, max_accel, lag)
    return (w * w - slow * slow) / (2 * max_accel) + slow * lag


def stopping_time(speed: float, max_accel: float, lag: float = 0.0) -> float:
    """Return the seconds a full stop from `speed` takes (see `stopping_distance`; behind a lag, to SETTLED)."""
    slow = lag_speed(speed, max_accel, lag)
    return (abs(speed) - slow) / max_accel + (lag * math.log(1.0 / SETTLED) if slow > 0 else 0.0)


def bicycle_step(state: np.ndarray, accel: float, steer: float, dt: float,
                 wheelbase: float) -> np.ndarray:
    """One explicit-Euler step of eq. (25)."""
    x, y, v, theta = (float(s) for s in state)
    return np.array([x + v * math.cos(theta) * dt,
                     y + v * math.sin(theta) * dt,
                     v + accel * dt,
                     theta + v * math.tan(steer) / wheelbase * dt])
