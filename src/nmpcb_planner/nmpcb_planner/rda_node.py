"""`rda_planner`: odom + obstacles + goal in, a time-parametrised `plan` out, at the plan rate.

A thin shell around `RdaPlanner`. A failed solve never stops the node: the last good plan is
published again (its stamps are absolute times, so a controller reads it moved on to now), and
with none yet a plan that holds the car where it is; every failure is counted on diagnostics.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.msg import Path
from rclpy.node import Node

from nmpcb_common.cdr import encode_path
from nmpcb_common.inputs import PlanningInputs
from nmpcb_common.node import (
    LATEST_QOS,
    Diagnostics,
    declare_parameters,
    spin_node,
)
from nmpcb_common.params import param
from nmpcb_common.vehicle import VehicleParams
from nmpcb_planner.rda import CONVERGED, RdaParams, RdaPlanner, RdaResult


@dataclass(frozen=True)
class RdaNodeParams:
    plan_rate: float = param(10.0, 'Hz', 'planning calls per second (RDA replans every dt)')
    odom_timeout: float = param(0.5, 's', 'odometry older than this: no new plan')
    goal: tuple = param((float('nan'),) * 3, 'm, m, rad', '[x, y, theta] in odom; NaN = wait for goal_pose')
    odom_frame: str = param('odom', '', 'frame of plan, goal and obstacles')
    odom_jump_tolerance: float = param(1.0, 'm',
                                       'odometry moving farther than the car can drive plus this is a jump: the '
                                       'planner starts afresh')

    def __post_init__(self):
        if not (self.plan_rate > 0 and self.odom_timeout > 0 and self.odom_jump_tolerance > 0):
            raise ValueError('plan_rate, odom_timeout and odom_jump_tolerance must be positive')
        if len(self.goal) != 3:
            raise ValueError('goal must be [x, y, theta]')


PARAMETERS = (('', RdaNodeParams), ('', RdaParams), ('vehicle.', VehicleParams))


class RdaNode(Node):
    def __init__(self, **node_options):
        # node_options (context, parameter_overrides) let a test hold the node in its process.
        super().__init__('rda_planner', **node_options)
        self.p, self.rda_params, self.vehicle = declare_parameters(self, PARAMETERS)
        self.planner = RdaPlanner(self.rda_params, self.vehicle)
        self.diag = Diagnostics(self)
        self.inputs = PlanningInputs(self, self.diag, self.p.odom_frame, self.vehicle.max_speed,
                                     self.p.odom_jump_tolerance)
        if np.all(np.isfinite(self.p.goal)):
            self.inputs.set_goal(np.array(self.p.goal, dtype=float), 'parameter goal')
        self.inputs.subscribe(goal=True)
        self.plan_pub = self.create_publisher(Path, 'plan', LATEST_QOS)
        self.create_timer(1.0 / self.p.plan_rate, self._on_timer)

    def destroy_node(self) -> None:
        self.inputs.destroy()
        super().destroy_node()

    def _on_timer(self) -> None:
        inputs = self.inputs
        inputs.take_odometry()
        if inputs.goal is None:
            self.diag.status(DiagnosticStatus.WARN, 'no goal')
            return
        if inputs.state is None or inputs.odom_age() > self.p.odom_timeout:
            self.diag.count('odom_stale')
            self.diag.status(DiagnosticStatus.WARN, 'odom stale')
            return
        if inputs.jumped:
            inputs.jumped = False
            self.planner.reset()      # the last good plan and the duals belong to where the car was
        plan = self.planner.plan(inputs.state, inputs.goal, inputs.polygons, inputs.now(), inputs.ids)
        stamp = self.get_clock().now().to_msg()
        self.plan_pub.publish(encode_path(plan.plan, self.p.odom_frame, stamp.sec, stamp.nanosec))
        self._report(plan)

    def _report(self, plan: RdaResult) -> None:
        d = self.diag
        d.count('plans')
        d.count(f'status_{plan.status}')
        d.set('solve_time_ms', plan.solve_time * 1e3)
        d.set('status', plan.status)
        d.set('iterations', plan.iterations)
        d.set('residual_m', plan.residual)
        d.set('obstacles_in_problem', plan.obstacles)
        d.set('min_clearance_m', plan.min_clearance)
        d.set('reference', plan.reference)
        if self.rda_params.reference == 'global' and plan.reference == 'dubins':
            d.count('global_path_missing')
        if plan.fallback:
            d.count('failures')
            d.status(DiagnosticStatus.WARN, f'solve failed ({plan.reason}); last good plan kept')
        elif plan.status != CONVERGED:
            d.status(DiagnosticStatus.OK, 'max iterations reached; plan used')
        else:
            d.status(DiagnosticStatus.OK, 'ok')


def main(args=None) -> None:
    spin_node(RdaNode, args)


if __name__ == '__main__':
    main()
