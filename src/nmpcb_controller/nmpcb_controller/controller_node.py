"""`mpc_controller`: odom + plan + obstacles in, cmd_vel out, at the control rate.

A thin shell around `MpcController`: converts messages, declares parameters, runs the timer.
It brakes (zero speed) while odometry is stale or no plan has come, and holds still at the goal.
Each command is computed for the time it will take effect (timer + command_latency + the car's
actuator_dead_time), from the odometry predicted over its age and the commands in flight. The
obstacles' velocities come from `obstacles/tracks`, paired with the obstacle set by stamp;
without tracks of that stamp, or with tracks older than `tracks_timeout`, every obstacle is
taken as static (counted).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from time import perf_counter
from typing import Optional

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Path
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from std_srvs.srv import SetBool

from nmpcb_common.cdr import decode_path, encode_path
from nmpcb_common.inputs import PlanningInputs
from nmpcb_common.node import (
    LATEST_QOS,
    RELIABLE_QOS,
    Diagnostics,
    declare_parameters,
    spin_node,
)
from nmpcb_common.params import param
from nmpcb_common.plan import Plan
from nmpcb_common.vehicle import VehicleParams
from nmpcb_controller.controller import ControlOutput, MpcController, ObstacleMotion
from nmpcb_controller.deadline import DONE, DeadlineRunner
from nmpcb_controller.ocp import MpcParams

try:    # ackermann_msgs is not everywhere (not in the PyPI wheels); `drive` only where it is
    from ackermann_msgs.msg import AckermannDriveStamped
except ImportError:
    AckermannDriveStamped = None


@dataclass(frozen=True)
class ControllerNodeParams:
    control_rate: float = param(10.0, 'Hz', 'control steps per second; the OCP step dt should be 1 / control_rate')
    step_on_obstacles: bool = param(True, '',
                                    'step as soon as a new obstacle set arrives (scan-synchronised, least latency); '
                                    'the timer steps only when none came for obstacles_timeout')
    obstacles_timeout: float = param(0.12, 's', 'with step_on_obstacles: the timer steps when no obstacle set came '
                                     'for this long (a late or lost scan); over one control period, so that the '
                                     'timer never takes the steps from the scans')
    odom_timeout: float = param(0.3, 's', 'odometry older than this: brake')
    obstacles_max_age: float = param(0.5, 's', 'no obstacle set came for this long, or none yet (perception silent or '
                                     'rejecting every scan): brake, counted obstacles_stale')
    tracks_timeout: float = param(0.3, 's', 'obstacles/tracks older than this, or none with the obstacles\' stamp: '
                                  'every obstacle is taken as static (counted tracks_stale, tracks_missing)')
    command_latency: float = param(0.02, 's',
                                   'from the timer to the command reaching the driver (compute + transport); the '
                                   'state is predicted to then, and the actuator_dead_time after it')
    step_timeout: float = param(0.08, 's', 'a step not done this long after it began: command a stop now (counted '
                                'step_late) and let it end in the background, no new step before it has (counted '
                                'step_busy); under one control period, so the driver never waits for a command past '
                                'its watchdog')
    goal_tolerance: float = param(0.5, 'm', 'within this of the last plan pose, hold still')
    cmd_vel_stamped: bool = param(True, '', 'publish TwistStamped (false: plain Twist)')
    publish_drive: bool = param(True, '', 'also publish ackermann drive where ackermann_msgs imports')
    base_frame: str = param('base_link', '', 'frame of cmd_vel')
    odom_frame: str = param('odom', '', 'frame of plan, obstacles and local_plan')
    autostart: bool = param(True, '', 'configure and activate at start-up (false: wait for a lifecycle manager)')

    def __post_init__(self):
        if not (self.control_rate > 0 and self.odom_timeout > 0 and self.goal_tolerance >= 0
                and self.obstacles_max_age > self.obstacles_timeout
                and 0 <= self.command_latency < 1.0 / self.control_rate
                and 0 < self.step_timeout < 1.0 / self.control_rate
                and self.obstacles_timeout > 1.0 / self.control_rate and self.tracks_timeout > 0):
            raise ValueError('control_rate, odom_timeout and tracks_timeout must be positive, goal_tolerance >= 0, '
                             'command_latency in [0, 1 / control_rate), step_timeout in (0, 1 / control_rate), '
                             'obstacles_max_age > obstacles_timeout > 1 / control_rate')


PARAMETERS = (('', ControllerNodeParams), ('', MpcParams), ('vehicle.', VehicleParams))


class ControllerNode(LifecycleNode):
    """The controller as a managed node: it follows plans only while active and enabled.

    Unconfigured, inactive, or disabled by the `enable` service (std_srvs/SetBool), it commands a
    stop (zero speed: the driver brakes within its limits) every control period, and keeps doing
    so; configuring builds the OCPs, activating starts from a fresh warm start.
    """

    def __init__(self, **node_kwargs):
        super().__init__('mpc_controller', **node_kwargs)
        self.p, self.mpc_params, self.vehicle = declare_parameters(self, PARAMETERS)
        if abs(self.mpc_params.dt * self.p.control_rate - 1.0) > 1e-6:
            self.get_logger().warning(f'dt {self.mpc_params.dt} s differs from 1 / control_rate; '
                                      'the prediction and the control period disagree')
        self.controller: Optional[MpcController] = None
        self._stepper = DeadlineRunner('mpc_step')
        self._commanded_steer = 0.0
        self._active = False
        self._enabled = True
        self.diag = Diagnostics(self)
        self.diag.set('formulation', self.mpc_params.formulation)
        self.diag.set('solver', self.mpc_params.solver)

        self._plan = None
        self.inputs = PlanningInputs(self, self.diag, self.p.odom_frame)
        self.inputs.subscribe(goal=False, on_obstacles=self._on_obstacles, tracks=self.mpc_params.predict_obstacles)
        self.create_subscription(Path, 'plan', self._on_plan, LATEST_QOS, raw=True)
        cmd_type = TwistStamped if self.p.cmd_vel_stamped else Twist
        self.cmd_pub = self.create_publisher(cmd_type, 'cmd_vel', LATEST_QOS)
        self.local_plan_pub = self.create_publisher(Path, 'local_plan', RELIABLE_QOS)
        self.drive_pub = (self.create_publisher(AckermannDriveStamped, 'drive', LATEST_QOS)
                          if AckermannDriveStamped is not None and self.p.publish_drive else None)
        self._period = 1.0 / self.p.control_rate
        self._last_step = -math.inf
        # Stepping on obstacles, the timer is a watchdog that each obstacle-driven step resets: it
        # fires only when no set came for obstacles_timeout (a poll several times a period cost
        # the node a wake-up each time).
        self._timer = self.create_timer(self.p.obstacles_timeout if self.p.step_on_obstacles else self._period,
                                        self._step)
        self.create_service(SetBool, '~/enable', self._on_enable)
        if self.p.autostart:
            self.trigger_configure()
            self.trigger_activate()

    # --- the lifecycle ----------------------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        start = perf_counter()
        self.controller = MpcController(self.mpc_params, self.vehicle)
        built = perf_counter()
        self.controller.warm_up()
        self.get_logger().info(f'OCPs built in {built - start:.2f} s, warmed up in {perf_counter() - built:.2f} s')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stepper.settle()
        self.controller.reset()
        self._active = True
        self.get_logger().info('active: following plans')
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self.get_logger().info('inactive: commanding a stop')
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stepper.settle()
        self.controller = None
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        self.inputs.destroy()
        super().destroy_node()

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        return TransitionCallbackReturn.SUCCESS

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        """Take the operator's button: false stops the car (and holds it), true lets it go on."""
        if request.data and not self._enabled and self.controller is not None:
            self._stepper.settle()
            self.controller.reset()
        self._enabled = bool(request.data)
        response.success = True
        response.message = 'enabled' if self._enabled else 'disabled: commanding a stop'
        self.get_logger().info(response.message)
        return response

    def _now(self) -> float:
        return self.inputs.now()

    def _on_plan(self, data: bytes) -> None:
        path = self.diag.decoded(decode_path, data, 'plan_malformed', 'plan')
        if path is None:
            return
        _, times, poses = path
        plan = Plan.of_timed_poses(times, poses)
        if plan is None:
            self.diag.count('plan_rejected')
            return
        self._plan = plan

    def _motion(self, now: float) -> Optional[ObstacleMotion]:
        """Return the motion of the obstacle set from the tracks of its scan; None (all static) without."""
        stamp = self.inputs.obstacles_stamp
        if not self.mpc_params.predict_obstacles or stamp is None or not self.inputs.ids:
            return None
        tracks = self.inputs.tracks
        if tracks is None or tracks.stamp != stamp:
            self.diag.count('tracks_missing')
            return None
        time = stamp[0] + stamp[1] * 1e-9
        if now - time > self.p.tracks_timeout:
            self.diag.count('tracks_stale')
            return None
        return ObstacleMotion.of_tracks(tracks, self.inputs.ids, time)

    def _on_obstacles(self) -> None:
        # A set right after a timer step (a late scan) waits for the next one: at most one
        # step per half period, so the rate stays the control rate.
        if self.p.step_on_obstacles and self._now() - self._last_step >= self._period / 2:
            self._step()
            self._timer.reset()

    def _step(self) -> None:
        now = self._now()
        self._last_step = now
        if not self._active:
            self._brake('inactive')
            return
        if not self._enabled:
            self._brake('disabled')
            return
        self.inputs.take_odometry()
        if self.inputs.state is None or self.inputs.odom_age() > self.p.odom_timeout:
            self._brake('odom_stale')
            return
        if self._plan is None:
            self._brake('no_plan')
            return
        if self.inputs.obstacles_age() > self.p.obstacles_max_age:
            self._brake('obstacles_stale')
            return
        state = self.inputs.state
        if np.hypot(*(self._plan.end[:2] - state[:2])) <= self.p.goal_tolerance:
            self._brake('at_goal')
            return
        p = self.mpc_params
        applies = self.controller.takes_effect(now + self.p.command_latency)
        reference = self._plan.sample(applies, p.horizon, p.dt)
        outcome, out = self._stepper.run(self.p.step_timeout, self.controller.step, state, reference,
                                         self.inputs.polygons, applies, self.inputs.ids,
                                         state_time=self.inputs.state_time, motion=self._motion(now))
        if outcome != DONE:
            self._brake(f'step_{outcome}')
            return
        self._publish(out.speed, out.yaw_rate, out.steer, out.accel)
        self._publish_local_plan(out)
        self._report(out)

    def _brake(self, why: str) -> None:
        self.diag.count(why)
        self.diag.status(DiagnosticStatus.WARN if why != 'at_goal' else DiagnosticStatus.OK, why)
        # The steering held, as cmd_vel's zero speed means to the driver: the stops the controller
        # certifies brake with the steering the car has.
        self._publish(0.0, 0.0, self._commanded_steer, -self.vehicle.max_accel)

    def _publish(self, speed: float, yaw_rate: float, steer: float, accel: float) -> None:
        self._commanded_steer = steer
        stamp = self.get_clock().now().to_msg()
        twist = Twist()
        twist.linear.x, twist.angular.z = float(speed), float(yaw_rate)
        if self.p.cmd_vel_stamped:
            msg = TwistStamped(twist=twist)
            msg.header.stamp, msg.header.frame_id = stamp, self.p.base_frame
            self.cmd_pub.publish(msg)
        else:
            self.cmd_pub.publish(twist)
        if self.drive_pub is not None:
            drive = AckermannDriveStamped()
            drive.header.stamp, drive.header.frame_id = stamp, self.p.base_frame
            drive.drive.steering_angle, drive.drive.speed = float(steer), float(speed)
            drive.drive.acceleration = float(accel)
            self.drive_pub.publish(drive)

    def _publish_local_plan(self, out: ControlOutput) -> None:
        horizon = Plan.of_states(out.horizon, self._now(), self.mpc_params.dt)
        stamp = self.get_clock().now().to_msg()
        self.local_plan_pub.publish(encode_path(horizon, self.p.odom_frame, stamp.sec, stamp.nanosec))

    def _report(self, out: ControlOutput) -> None:
        d = self.diag
        d.set('solve_time_ms', out.solve_time * 1e3)
        d.set('iterations', out.iterations)
        d.set('solver_status', out.status)
        d.set('obstacles_in_ocp', out.obstacles)
        d.set('accepted_unconverged', self.controller.accepted_unconverged)
        d.set('stops_past_moving', self.controller.stops_past_moving)
        for reason, n in self.controller.fallbacks.items():
            d.set(f'fallback_{reason}', n)
        d.count('steps')
        if out.fallback:
            d.status(DiagnosticStatus.WARN, f'fallback: {out.reason}')
        else:
            d.status(DiagnosticStatus.OK, 'ok')

    def finish(self) -> None:
        """Let a step in flight end before the node goes (spin_node calls this at shutdown)."""
        self._stepper.close()


def main(args=None) -> None:
    spin_node(ControllerNode, args)


if __name__ == '__main__':
    main()
