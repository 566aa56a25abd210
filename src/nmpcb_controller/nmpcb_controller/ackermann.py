"""cmd_vel (speed, yaw rate) <-> Ackermann drive (speed, steering angle), and a command watchdog.

Both serve drivers that take `ackermann_msgs/AckermannDriveStamped` on `drive`; the watchdog
is the driver-side one.

Pure: no rclpy, no ackermann_msgs. The steering geometry is the car's own
(`VehicleParams.steering_for` / `.yaw_rate_for`, the bicycle model of eq. 25), so the adapter, the
simulator and the controller cannot disagree about it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Tuple

from nmpcb_common.vehicle import CommandRejected, VehicleParams


@dataclass(frozen=True)
class DriveCommand:
    speed: float           # m/s along base_link x; negative is reverse
    steering_angle: float  # rad, bicycle-model front wheel angle; positive turns left (REP-103)


def to_drive(vehicle: VehicleParams, speed: float, yaw_rate: float,
             previous_steering: float = 0.0) -> DriveCommand:
    """Return the drive command for a cmd_vel.

    Steering = atan(omega L / v) clipped to the steering limit; at standstill the previous
    steering is held (no yaw rate can define it there).
    """
    return DriveCommand(speed, vehicle.steering_for(speed, yaw_rate, previous_steering))


def to_twist(vehicle: VehicleParams, drive: DriveCommand) -> Tuple[float, float]:
    """(speed, yaw rate) that a drive command produces: omega = v tan(delta) / L."""
    return drive.speed, vehicle.yaw_rate_for(drive.speed, drive.steering_angle)


class CommandWatchdog:
    """The command a driver should execute now.

    That is the latest accepted cmd_vel, converted, or zero speed (steering held) once no fresh
    command arrived within `timeout` seconds.

    Speeds beyond the car's limits are clipped to them and counted; non-finite commands are
    rejected, so they count as no command and the watchdog stops the car.
    """

    def __init__(self, vehicle: VehicleParams, timeout: float):
        if not timeout > 0:
            raise ValueError(f'command timeout must be positive, got {timeout}')
        self.vehicle = vehicle
        self.timeout = timeout
        self.clipped = 0
        self.stops = 0
        self._command = DriveCommand(0.0, 0.0)
        self._last_time: Optional[float] = None
        self._stopped = True

    def command(self, speed: float, yaw_rate: float, now: float) -> DriveCommand:
        if not (math.isfinite(speed) and math.isfinite(yaw_rate)):
            raise CommandRejected(f'non-finite command: speed {speed}, yaw rate {yaw_rate}')
        v = self.vehicle
        clipped = min(max(speed, v.min_speed), v.max_speed)
        if clipped != speed:
            self.clipped += 1
        self._command = to_drive(v, clipped, yaw_rate, self._command.steering_angle)
        self._last_time = now
        self._stopped = False
        return self._command

    def output(self, now: float) -> DriveCommand:
        if not self._stopped and now - self._last_time > self.timeout:
            self._stopped = True
            self.stops += 1
        if self._stopped:
            return DriveCommand(0.0, self._command.steering_angle)
        return self._command

    @property
    def stopped(self) -> bool:
        """True before the first command and after a timeout, until the next command."""
        return self._stopped
