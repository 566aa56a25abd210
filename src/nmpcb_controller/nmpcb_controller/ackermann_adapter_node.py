"""`ackermann_adapter`: cmd_vel -> `drive` (ackermann_msgs/AckermannDriveStamped).

It serves drivers of the F1TENTH/VESC kind, with the driver-side command watchdog.

The command is republished at `publish_rate` so the driver always holds a fresh one, and becomes
zero speed (steering held) when no cmd_vel arrived within `command_timeout`. Runs only where
ackermann_msgs is installed (a full ROS install; not the PyPI wheels).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.node import Node

from nmpcb_common.node import (
    LATEST_QOS,
    Diagnostics,
    declare_parameters,
    spin_node,
)
from nmpcb_common.params import param
from nmpcb_common.vehicle import CommandRejected, VehicleParams
from nmpcb_controller.ackermann import CommandWatchdog, DriveCommand

try:
    from ackermann_msgs.msg import AckermannDriveStamped
except ImportError:
    AckermannDriveStamped = None

MISSING_MSGS = ('ackermann_adapter: ackermann_msgs is not installed here, so there is no `drive` '
                'to publish. On a ROS 2 Jazzy install: sudo apt install ros-jazzy-ackermann-msgs. '
                'A driver that takes cmd_vel (TwistStamped) needs no adapter.')


@dataclass(frozen=True)
class AdapterParams:
    cmd_vel_stamped: bool = param(True, '', 'cmd_vel is TwistStamped (false: plain Twist)')
    command_timeout: float = param(0.2, 's', 'no fresh cmd_vel for this long: zero speed, steering held (watchdog)')
    publish_rate: float = param(50.0, 'Hz', 'republishing of drive, and watchdog checks')
    frame_id: str = param('base_link', '', 'header.frame_id of drive')

    def __post_init__(self):
        if not (self.command_timeout > 0 and self.publish_rate > 0):
            raise ValueError('command_timeout and publish_rate must be positive')
        if 1.0 / self.publish_rate >= self.command_timeout:
            raise ValueError('publish_rate must check the watchdog more often than command_timeout')


PARAMETERS = (('', AdapterParams), ('vehicle.', VehicleParams))


class AckermannAdapter(Node):
    def __init__(self):
        super().__init__('ackermann_adapter')
        self.p, vehicle = declare_parameters(self, PARAMETERS)
        self.watchdog = CommandWatchdog(vehicle, self.p.command_timeout)
        self.diag = Diagnostics(self)
        self.drive_pub = self.create_publisher(AckermannDriveStamped, 'drive', LATEST_QOS)
        cmd_type = TwistStamped if self.p.cmd_vel_stamped else Twist
        self.create_subscription(cmd_type, 'cmd_vel', self._on_cmd_vel, LATEST_QOS)
        self.create_timer(1.0 / self.p.publish_rate, self._on_timer)
        self.get_logger().info(f'cmd_vel ({cmd_type.__name__}) -> drive; wheelbase {vehicle.wheelbase} m, '
                               f'steering limit {vehicle.max_steer} rad, timeout {self.p.command_timeout} s')

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_cmd_vel(self, msg) -> None:
        twist = msg.twist if isinstance(msg, TwistStamped) else msg
        try:
            command = self.watchdog.command(twist.linear.x, twist.angular.z, self._now())
        except CommandRejected as err:
            self.diag.count('rejected_commands')
            self.get_logger().warning(f'cmd_vel rejected: {err}', throttle_duration_sec=1.0)
            return
        self.diag.count('commands')
        # Publish at once rather than at the next tick: the controller's latency budget is small.
        self._publish(command)

    def _on_timer(self) -> None:
        command = self.watchdog.output(self._now())
        self._publish(command)
        self.diag.set('watchdog_stops', self.watchdog.stops)
        self.diag.set('clipped_speeds', self.watchdog.clipped)
        if self.watchdog.stopped:
            self.diag.status(DiagnosticStatus.WARN, 'no fresh cmd_vel: zero speed')
        else:
            self.diag.status(DiagnosticStatus.OK, 'ok')

    def _publish(self, command: DriveCommand) -> None:
        msg = AckermannDriveStamped()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.p.frame_id
        msg.drive.speed = float(command.speed)
        msg.drive.steering_angle = float(command.steering_angle)
        # acceleration and steering_angle_velocity stay 0, which ackermann_msgs defines as "as
        # quickly as possible": the MPC already keeps its speed changes within vehicle.max_accel.
        self.drive_pub.publish(msg)


def main(args=None) -> None:
    if AckermannDriveStamped is None:
        print(MISSING_MSGS, file=sys.stderr)
        raise SystemExit(2)
    spin_node(AckermannAdapter, args)


if __name__ == '__main__':
    main()
