"""The simulated car in its scenario: commands in, kinematics, watchdog, collision and goal.

The car takes what a driver takes: a commanded speed and yaw rate (cmd_vel). The speed is
tracked within the acceleration limit, the steering angle follows atan(omega L / v) within the
steering limit and rate, and eq. (25) is integrated at `physics_rate`, finer than control.

With perturbations (nmpcb_sim.perturbations) commands take effect late, the speed lags, the
wheels have play behind the steering servo, and the odometry (`odometry`) is dead-reckoned with
its errors, so it drifts from the true `state`. Collisions and the bounds are judged on the
truth; the goal, given in the odometry's frame, on the odometry: where the stack was told to go.

Moving obstacles (the scenario's walkers, nmpcb_common.moving) walk on the run's clock
(`run_time`). A contact with one is a `collision` when the car was moving (it drove into it),
`struck_while_stopped` when the car stood (slower than `stopped_contact_speed`) and the walker
walked into it; either ends the run. A scenario without walkers costs what it always did.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import Enum
from typing import Optional

import numpy as np

from nmpcb_common.geometry import wrap_angle
from nmpcb_common.obstacles import MovingRectangleClearance, RectangleClearance
from nmpcb_common.params import param
from nmpcb_common.scenario import Scenario
from nmpcb_common.vehicle import CommandRejected, VehicleParams, bicycle_step
from nmpcb_sim.perturbations import PerturbationParams, dead_reckon, lagged_accel, through_backlash


class Outcome(str, Enum):
    RUNNING = 'running'
    GOAL_REACHED = 'goal_reached'
    COLLISION = 'collision'
    TIMEOUT = 'timeout'
    OUT_OF_BOUNDS = 'out_of_bounds'
    GOAL_UNREACHABLE = 'goal_unreachable'     # the stack gave the goal up: it found no way there
    STRUCK_WHILE_STOPPED = 'struck_while_stopped'   # the car stood; a moving obstacle walked into it


# End states in which the car stays where it is, stopped.
CONTACT_OR_OUT = (Outcome.COLLISION, Outcome.OUT_OF_BOUNDS, Outcome.STRUCK_WHILE_STOPPED)


@dataclass(frozen=True)
class SimParams:
    physics_rate: float = param(200.0, 'Hz', 'integration of eq. (25), finer than control')
    command_timeout: float = param(0.2, 's', 'no fresh cmd_vel for this long: brake to a stop (the watchdog)')
    max_steer_rate: float = param(1.5, 'rad/s', 'steering actuator rate')
    speed_tolerance: float = param(0.05, 'm/s', 'commands beyond the speed limits by more than this are rejected')
    standstill_speed: float = param(0.01, 'm/s', 'slower, and commanded to stand: the watchdog has nothing to brake '
                                    'and counts no stop')
    stopped_contact_speed: float = param(0.05, 'm/s', 'a moving obstacle that touches the car while it is slower '
                                         'than this walked into it: outcome struck_while_stopped, not collision')

    def __post_init__(self):
        if self.physics_rate <= 0 or self.command_timeout <= 0 or self.max_steer_rate <= 0:
            raise ValueError('physics_rate, command_timeout and max_steer_rate must be positive')


class Simulator:
    """Lock-step simulation; `time` is simulated seconds since the start.

    The run's clock (`run_time`, what the time limit counts) starts with the first accepted
    command to move: a stack that is still starting up, or holds the car until its graph
    settled, does not eat into it. A stack that never tells the car to move times out the
    time limit after its first command.
    """

    def __init__(self, scenario: Scenario, vehicle: VehicleParams, params: SimParams = SimParams(),
                 perturbation: PerturbationParams = PerturbationParams()):
        self.scenario = scenario
        self.vehicle = vehicle
        self.params = params
        self.perturbation = perturbation
        x, y, theta = scenario.start
        self.state = np.array([x, y, 0.0, theta])
        self._odometry_pose = np.array([x, y, theta])
        self.steer = 0.0                  # of the wheels
        self._servo_steer = 0.0           # of the steering servo, the wheels behind it through the backlash
        # (when it takes effect, (speed, yaw rate) or None for a rejected command), oldest first
        self._commands: deque = deque()
        self.accel = 0.0
        self.time = 0.0
        self.outcome = Outcome.RUNNING
        self._given_up = False
        self._clearance = RectangleClearance(scenario.obstacles)
        self.min_clearance = self._footprint_clearance(math.inf)
        self._moving = list(scenario.moving_obstacles)
        self._moving_clearance = MovingRectangleClearance([m.shape for m in self._moving])
        self.min_moving_clearance = math.inf      # of the moving obstacles alone (min_clearance: of all)
        self.rejected_commands = 0
        self.watchdog_stops = 0
        self._target_speed = 0.0
        self._target_steer = 0.0
        self._last_command_time = -math.inf
        self.first_command_time: Optional[float] = None
        self.first_move_time: Optional[float] = None
        self._watchdog_active = True
        if self.min_clearance <= 0:
            self.outcome = Outcome.COLLISION
        elif self._moving:
            self._judge_moving_contact()

    def _footprint_clearance(self, within: float) -> float:
        """Clearance of the true footprint, exact up to `within` (see RectangleClearance)."""
        x, y, _, theta = self.state
        v = self.vehicle
        return self._clearance(v.footprint_centre(x, y, theta), theta, v.length, v.width, within)

    def command(self, speed: float, yaw_rate: float) -> None:
        """Take a driver command; it takes effect `command_latency` from now.

        Non-finite or out-of-range values are rejected at once (CommandRejected) and the car
        brakes when the command would have taken effect.
        """
        reason = self._rejection(speed, yaw_rate)
        self._commands.append((self.time + self.perturbation.command_latency, None if reason else (speed, yaw_rate)))
        self._apply_due_commands()
        if reason:
            self.rejected_commands += 1
            raise CommandRejected(reason)

    def _rejection(self, speed: float, yaw_rate: float) -> str:
        """Return why a command is rejected ('' when it is not)."""
        v = self.vehicle
        tol = self.params.speed_tolerance
        if not (math.isfinite(speed) and math.isfinite(yaw_rate)):
            return f'non-finite command (speed={speed}, yaw_rate={yaw_rate})'
        if not v.min_speed - tol <= speed <= v.max_speed + tol:
            return f'speed {speed:.3f} m/s outside [{v.min_speed}, {v.max_speed}]'
        return ''

    def _apply_due_commands(self) -> None:
        """Apply the commands whose moment has come (to the nearest physics step)."""
        half_step = 0.5 / self.params.physics_rate
        while self._commands and self._commands[0][0] <= self.time + half_step:
            _, command = self._commands.popleft()
            if command is None:
                self._target_speed = 0.0
            else:
                self._apply(*command)

    def _apply(self, speed: float, yaw_rate: float) -> None:
        v = self.vehicle
        self._target_speed = float(np.clip(speed, v.min_speed, v.max_speed))
        self._target_steer = v.steering_for(speed, yaw_rate, self._target_steer)
        self._last_command_time = self.time
        if self.first_command_time is None:
            self.first_command_time = self.time
        if self.first_move_time is None and self._target_speed != 0.0:
            self.first_move_time = self.time
        self._watchdog_active = False

    @property
    def braking(self) -> bool:
        return self._watchdog_active

    def step(self, duration: float) -> Outcome:
        """Advance by `duration` seconds in physics sub-steps; stops early at an end state."""
        dt = 1.0 / self.params.physics_rate
        steps = max(1, int(round(duration / dt)))
        v = self.vehicle
        p = self.perturbation
        for _ in range(steps):
            if self.outcome in CONTACT_OR_OUT:
                self.state[2] = 0.0
                self.accel = 0.0
                self.time += dt
                continue
            self._apply_due_commands()
            if not self._watchdog_active and self.time - self._last_command_time > self.params.command_timeout:
                self._watchdog_active = True
                if self._target_speed != 0.0 or abs(self.state[2]) > self.params.standstill_speed:
                    self.watchdog_stops += 1
            target_speed = 0.0 if self._watchdog_active else self._target_speed
            self.accel = lagged_accel(self.state[2], target_speed, dt, p.speed_time_constant, v.max_accel)
            max_delta = self.params.max_steer_rate * dt
            self._servo_steer += float(np.clip(self._target_steer - self._servo_steer, -max_delta, max_delta))
            self.steer = through_backlash(self.steer, self._servo_steer, p.steer_backlash)
            # The true motion over the step, as bicycle_step integrates it: the odometry's input.
            speed = float(self.state[2])
            yaw_rate = speed * math.tan(self.steer) / v.wheelbase
            self.state = bicycle_step(self.state, self.accel, self.steer, dt, v.wheelbase)
            self.state[3] = float(wrap_angle(self.state[3]))
            self._odometry_pose = dead_reckon(self._odometry_pose, speed, yaw_rate, dt, p)
            self.time += dt
            self._check_end_states()
        return self.outcome

    def _check_end_states(self) -> None:
        x, y = self.state[:2]
        self.min_clearance = min(self.min_clearance, self._footprint_clearance(max(self.min_clearance, 0.0)))
        if self.min_clearance <= 0.0:
            self.outcome = Outcome.COLLISION
            self.state[2] = 0.0
            return
        if self._moving and self._judge_moving_contact():
            self.state[2] = 0.0
            return
        x0, y0, x1, y1 = self.scenario.bounds
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            self.outcome = Outcome.OUT_OF_BOUNDS
            return
        if self.outcome is Outcome.RUNNING:
            if np.hypot(*(self.scenario.goal[:2] - self._odometry_pose[:2])) <= self.scenario.goal_tolerance:
                self.outcome = Outcome.GOAL_REACHED
            elif self._given_up and abs(self.state[2]) <= self.params.standstill_speed:
                self.outcome = Outcome.GOAL_UNREACHABLE
            elif self.run_time >= self.scenario.time_limit or self._never_told_to_move():
                self.outcome = Outcome.TIMEOUT

    def _judge_moving_contact(self) -> bool:
        """Take the clearance to the moving obstacles where they are now; return whether one touches the car.

        Who touched whom is told by the car's true speed: standing, it was struck.
        """
        x, y, speed, theta = self.state
        v = self.vehicle
        clearance = self._moving_clearance(v.footprint_centre(x, y, theta), theta, v.length, v.width,
                                           self.moving_offsets(), max(self.min_moving_clearance, 0.0))
        self.min_moving_clearance = min(self.min_moving_clearance, clearance)
        self.min_clearance = min(self.min_clearance, clearance)
        if clearance > 0.0:
            return False
        stood = abs(speed) < self.params.stopped_contact_speed
        self.outcome = Outcome.STRUCK_WHILE_STOPPED if stood else Outcome.COLLISION
        return True

    def moving_offsets(self) -> np.ndarray:
        """Return each moving obstacle's displacement (K, 2) from where it starts, at the run's time now."""
        t = self.run_time
        return np.array([m.offset_xy(t) for m in self._moving]).reshape(-1, 2)

    def moving_velocities(self) -> np.ndarray:
        """Return each moving obstacle's true velocity (K, 2) at the run's time now [m/s]."""
        t = self.run_time
        return np.array([m.velocity_at(t) for m in self._moving]).reshape(-1, 2)

    @property
    def obstacles(self) -> list:
        """Return the true obstacles where they are now: the static ones, then the moving ones.

        A static scenario's is its obstacle list itself (nothing is built).
        """
        if not self._moving:
            return self.scenario.obstacles
        return list(self.scenario.obstacles) + self.moving_obstacles

    @property
    def moving_obstacles(self) -> list:
        """Return the moving obstacles where they are now, in the scenario's order (their ids)."""
        return [m.shape.translated(d) for m, d in zip(self._moving, self.moving_offsets())]

    def give_up(self, given: bool = True) -> None:
        """Take the stack's word on the goal: given up (it found no way there), or taken up again.

        A run given up ends (goal_unreachable) once the car stands, so that its stop is judged too.
        """
        self._given_up = given
        self._check_end_states()

    def _never_told_to_move(self) -> bool:
        """Return whether the stack told the car only to stand, for the time limit since its first command."""
        return (self.first_move_time is None and self.first_command_time is not None
                and self.time - self.first_command_time >= self.scenario.time_limit)

    @property
    def run_time(self) -> float:
        """Simulated seconds since the first command to move (0 before it)."""
        return 0.0 if self.first_move_time is None else self.time - self.first_move_time

    @property
    def yaw_rate(self) -> float:
        return self.vehicle.yaw_rate_for(self.state[2], self.steer)

    @property
    def odometry(self) -> np.ndarray:
        """Return [x, y, v, theta] as the car's odometry measures them (the true `state` with no errors)."""
        x, y, theta = self._odometry_pose
        return np.array([x, y, (1.0 + self.perturbation.odom_scale_error) * self.state[2], theta])

    @property
    def odometry_yaw_rate(self) -> float:
        return self.yaw_rate + self.perturbation.odom_yaw_rate_bias

    @property
    def odometry_error(self) -> float:
        """Return the distance [m] between where the odometry has the car and where it is."""
        return float(np.hypot(*(self._odometry_pose[:2] - self.state[:2])))
