"""The planner node shared by `neural_dubins_planner` and `dubins_planner`.

Odometry, obstacles and a goal in; each planning step, the time-parametrised plan
(nav_msgs/Path, each pose stamped with its reference time) and the target out. The planning
is all in planner.py.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Optional

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from std_msgs.msg import String

from nmpcb_common.cdr import encode_path
from nmpcb_common.inputs import PlanningInputs
from nmpcb_common.msgconv import seconds_to_stamp, yaw_to_quaternion
from nmpcb_common.node import (
    LATCHED_QOS,
    LATEST_QOS,
    RELIABLE_QOS,
    Diagnostics,
    declare_parameters,
)
from nmpcb_common.params import param
from nmpcb_common.plan import Plan
from nmpcb_common.vehicle import VehicleParams
from nmpcb_planner.planner import GoalRefused, NeuralDubinsPlanner, PlannerParams, PlannerResult
from nmpcb_planner.recovery import REVERSE, ROUTE, UNREACHABLE


@dataclass(frozen=True)
class PlannerNodeParams:
    rate: float = param(10.0, 'Hz', 'planning steps per second')
    frame_id: str = param('odom', '', 'frame of odom, goal_pose, obstacles and plan')
    goal: tuple = param((float('nan'),) * 3, 'm, m, rad', '[x, y, theta] used until a goal_pose arrives; NaN = none')
    odom_jump_tolerance: float = param(1.0, 'm', 'odometry moving farther than the car can drive plus this between '
                                       'two messages is a jump (a reset, a new scenario): the planner starts a new '
                                       'episode')
    autostart: bool = param(True, '', 'configure and activate at start-up (false: wait for a lifecycle manager)')

    def __post_init__(self):
        if not (self.rate > 0 and self.odom_jump_tolerance > 0):
            raise ValueError('rate and odom_jump_tolerance must be positive')
        if len(self.goal) != 3:
            raise ValueError('goal must be [x, y, theta]')


PARAMETERS = (('', PlannerNodeParams), ('planner.', PlannerParams), ('vehicle.', VehicleParams))


# What `goal_status` says for a plan's source (any other: 'active').
GOAL_STATUS = {'hold': 'reached', 'refused': 'refused', UNREACHABLE: 'unreachable'}


class PlannerNode(LifecycleNode):
    """The planner as a managed node: it plans only while active.

    Configuring loads the network; deactivating publishes a plan that holds the car where it is.
    """

    def __init__(self, name: str, use_network: bool):
        super().__init__(name)
        self.p, self._params, self._vehicle = declare_parameters(self, PARAMETERS)
        self._use_network = use_network
        self.core: Optional[NeuralDubinsPlanner] = None
        self._active = False
        self._refused_goal: Optional[np.ndarray] = None
        self._reached_goal: Optional[np.ndarray] = None
        self.diagnostics = Diagnostics(self)
        self.inputs = PlanningInputs(self, self.diagnostics, self.p.frame_id, self._vehicle.max_speed,
                                     self.p.odom_jump_tolerance)
        if np.all(np.isfinite(self.p.goal)):
            self.inputs.set_goal(np.array(self.p.goal, dtype=float), 'parameter goal')
        # The tracks say which obstacles move: the route search never keeps those once perception lets them go.
        self.inputs.subscribe(goal=True, tracks=True)
        self.plan_pub = self.create_publisher(Path, 'plan', LATEST_QOS)
        self.target_pub = self.create_publisher(PoseStamped, 'plan/target', RELIABLE_QOS)
        self.goal_status_pub = self.create_publisher(String, 'goal_status', LATCHED_QOS)
        self._goal_status = ''
        self.create_timer(1.0 / self.p.rate, self._step)
        if self.p.autostart:
            self.trigger_configure()
            self.trigger_activate()

    # --- the lifecycle ----------------------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.core = NeuralDubinsPlanner(self._params, self._vehicle, self._use_network)
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.core.reset()
        self._reached_goal = None
        self._active = True
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self.inputs.take_odometry()
        if self.inputs.state is not None:
            now = self.inputs.now()
            pose = self.inputs.state[[0, 1, 3]]
            self._publish(PlannerResult(Plan.hold(pose, now), pose, 'hold'), now)
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.core = None
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        self.inputs.destroy()
        super().destroy_node()

    # --- the step ---------------------------------------------------------------------------

    def _step(self) -> None:
        self.inputs.take_odometry()
        state, goal = self.inputs.state, self.inputs.goal
        if not self._active or state is None or goal is None:
            return
        if self.inputs.jumped:
            # The episode (its scene frame, the path so far) belongs to where the car was.
            self.inputs.jumped = False
            self.core.reset()
            self._reached_goal = None
            self.get_logger().info('odometry jumped: planning to the goal afresh')
        now = self.inputs.now()
        started = time.perf_counter()
        try:
            ids, tracks = self.inputs.ids, self.inputs.tracks
            moving = set() if tracks is None else {int(i) for i, m in zip(tracks.ids, tracks.moving) if m}
            result = self.core.plan(state, goal, self.inputs.polygons, now, ids=ids, moving=[i in moving for i in ids])
        except GoalRefused as refused:
            if self._refused_goal is None or not np.array_equal(self._refused_goal, goal):
                self.get_logger().error(f'goal refused: {refused}')
                self.diagnostics.count('goals_refused')
                self._refused_goal = goal.copy()
            self.diagnostics.status(DiagnosticStatus.WARN, f'goal refused: {refused}')
            pose = state[[0, 1, 3]]
            result = PlannerResult(Plan.hold(pose, now), pose, 'refused')
        self.diagnostics.set('plan_ms', (time.perf_counter() - started) * 1e3)
        self.diagnostics.set('source', result.source)
        self.diagnostics.count('plans')
        if result.fallback:
            self.diagnostics.count(f'fallback_{result.fallback}')
        if result.source == 'hold' and not np.array_equal(self._reached_goal, goal):
            self.get_logger().info('goal reached: holding')
            self._reached_goal = goal.copy()
        recovery = self.core.recovery
        self.diagnostics.set('recovery', recovery.mode)
        self.diagnostics.set('deadlocks', recovery.deadlocks)
        self.diagnostics.set('blocked_ways', recovery.blocked_ways)
        if result.source == UNREACHABLE:
            self.diagnostics.status(DiagnosticStatus.ERROR, 'goal_unreachable: no route to the goal; holding')
        elif result.source == ROUTE and recovery.guiding:
            self.diagnostics.status(DiagnosticStatus.OK, 'route round a blocked way')
        elif result.source in (REVERSE, ROUTE):
            self.diagnostics.status(DiagnosticStatus.WARN, f'recovering from a deadlock: {result.source}')
        elif result.source != 'refused':
            self.diagnostics.status(DiagnosticStatus.OK, result.source)
        self._publish(result, now)
        self._report_goal(GOAL_STATUS.get(result.source, 'active'))

    def _report_goal(self, status: str) -> None:
        """Publish the goal's status when it changes (latched: a late subscriber gets it too)."""
        if status != self._goal_status:
            if status == 'unreachable':
                self.get_logger().error('goal unreachable: no route around the obstacles; holding still')
            self._goal_status = status
            self.goal_status_pub.publish(String(data=status))

    def _pose(self, x: float, y: float, theta: float, stamp) -> PoseStamped:
        msg = PoseStamped()
        msg.header.stamp = stamp
        msg.header.frame_id = self.p.frame_id
        msg.pose.position.x, msg.pose.position.y = float(x), float(y)
        msg.pose.orientation = yaw_to_quaternion(float(theta))
        return msg

    def _publish(self, result: PlannerResult, now: float) -> None:
        stamp = seconds_to_stamp(now)
        self.plan_pub.publish(encode_path(result.plan, self.p.frame_id, stamp.sec, stamp.nanosec))
        self.target_pub.publish(self._pose(*result.target, stamp))
