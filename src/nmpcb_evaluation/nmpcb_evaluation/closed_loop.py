"""Closed loop without ROS: the simulator core and the controller core in lock-step, in process.

Each control step: the planner (`planner.plan(state, goal, obstacles, t, ids, moving)`, see Planner) gives a
time-parametrised reference (every `replan_every` steps), the controller gets the sim's
odometry (the true state, unless a perturbation makes it drift) and the scenario's true
obstacles (as in the paper's simulation; its walkers where they are at that moment, with their
true velocities) or, with a `SimulatedPerception`, the polygons the perception core makes of a
simulated scan with the velocities its tracker estimates, and its (speed, yaw rate) goes through
`Simulator.command`, exactly what cmd_vel would carry. `perturbation` makes the car and its
LiDAR less kind, as the same parameters do in the graph's simulator (nmpcb_sim.perturbations).

A loaded computer, made deterministic: `command_delay` seconds pass between the state's
measurement and the command taking effect (the car drives on under the previous command
meanwhile, as with a node's odometry age and compute time), and on the steps `deadline_trips`
names the solve misses its deadline (its result is not used), whatever the wall clock says.
"""
from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Collection, Dict, List, Optional, Protocol, Tuple

import numpy as np

from nmpcb_common.scenario import Scenario
from nmpcb_common.vehicle import CommandRejected, VehicleParams
from nmpcb_controller.controller import MpcController, ObstacleMotion
from nmpcb_perception.params import PerceptionParams
from nmpcb_perception.pipeline import ScanToPolygons
from nmpcb_planner.recovery import UNREACHABLE
from nmpcb_sim.lidar import Lidar, LidarParams
from nmpcb_sim.perturbations import PerturbationParams
from nmpcb_sim.world import Outcome, SimParams, Simulator


class Planner(Protocol):
    """What the closed loop plans with.

    `plan(state, goal, obstacles, t, ids, moving)` returns a result with its `plan` (a Plan) and
    its `source` ('unreachable': the planner gave the goal up; the run ends once the car
    stands). With perception, `ids` are the obstacles' stable keys and `moving` (n,) whether
    each is judged moving; with known obstacles both are None.
    """

    def plan(self, state: np.ndarray, goal: np.ndarray, obstacles: list, t: float,
             ids: Optional[list] = None, moving: Optional[np.ndarray] = None): ...


class SimulatedPerception:
    """The obstacles as the car perceives them.

    Each control step, a scan of the simulated LiDAR at the car's true pose goes through the
    perception core with the car's odometry (what the node graph does at the scan rate). Call
    with the Simulator; returns (polygons, their stable ids, their motion as its tracks give it).
    """

    def __init__(self, lidar: LidarParams, perception: PerceptionParams, seed: int = 0,
                 perturbation: PerturbationParams = PerturbationParams(), vehicle: VehicleParams = VehicleParams()):
        self.lidar = Lidar(lidar, np.random.default_rng(seed), perturbation)
        self.core = ScanToPolygons(perception, vehicle)
        self._last: Tuple[list, list, ObstacleMotion] = ([], [], ObstacleMotion(np.zeros((0, 2)), np.zeros(0), 0.0))

    def __call__(self, sim: Simulator) -> Tuple[list, list, ObstacleMotion]:
        x, y, _, theta = sim.odometry
        self.core.add_odometry(sim.time, x, y, theta)
        scan = self.lidar.scan_data(sim.state[[0, 1, 3]], sim.obstacles, sim.time)
        result = self.core.process(scan)
        if result.rejected is not None:
            # The node publishes nothing for it: its readers keep the set they have.
            return self._last
        ids = [o.id for o in result.obstacles]
        self._last = ([o.polygon for o in result.obstacles], ids, ObstacleMotion.of_tracks(result.tracks, ids,
                                                                                           scan.stamp))
        return self._last


def true_motion(sim: Simulator) -> ObstacleMotion:
    """Return the true motion of `sim.obstacles`: the static ones still, the walkers at their velocity, exactly."""
    walkers = sim.moving_velocities()
    velocities = np.vstack([np.zeros((len(sim.scenario.obstacles), 2)), walkers])
    return ObstacleMotion(velocities, np.zeros(len(velocities)), sim.time)


@dataclass
class RunRecord:
    scenario: str
    outcome: str
    time: float                                   # simulated seconds to the end
    planner_ms: List[float] = field(default_factory=list)      # per planning call
    controller_ms: List[float] = field(default_factory=list)   # per step: all of controller.step
    solve_ms: List[float] = field(default_factory=list)        # per step: the solver call alone
    iterations: List[int] = field(default_factory=list)
    obstacles: List[int] = field(default_factory=list)         # obstacles in the OCP per step
    fallbacks: Dict[str, int] = field(default_factory=dict)    # by reason
    failures: int = 0                                          # steps whose solve was not used
    unconverged: int = 0                                       # used solves that were feasible, not converged
    rejected_commands: int = 0
    min_clearance: float = float('inf')                        # true footprint, metres
    min_moving_clearance: Optional[float] = None               # to the walkers alone; None without any
    trajectory: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))

    @property
    def success(self) -> bool:
        return self.outcome == Outcome.GOAL_REACHED.value


def run_closed_loop(scenario: Scenario, vehicle: VehicleParams, controller: MpcController,
                    planner: Planner, replan_every: int = 1, sim_params: SimParams = SimParams(),
                    command_delay: float = 0.0, deadline_trips: Collection[int] = (),
                    perception: Optional[SimulatedPerception] = None,
                    commands_stop_at: Optional[int] = None,
                    perturbation: PerturbationParams = PerturbationParams()) -> RunRecord:
    """One run to its end.

    Planner and controller get the scenario's true obstacles, or with `perception` what it
    perceives each step. From step `commands_stop_at` on no command is sent (a crashed
    controller): the sim's watchdog brakes the car, and the run ends when it stands still
    (outcome `running`) or at an end state. `perturbation` is the simulator's; give
    `perception` the same.
    """
    if not 0.0 <= command_delay < controller.params.dt:
        raise ValueError('command_delay must lie in [0, dt)')
    sim = Simulator(scenario, vehicle, sim_params, perturbation)
    controller.reset()
    # A planner with episode state starts afresh: scenarios may share a goal (every line
    # scenario ends at the same point), which alone would not start a new episode.
    if hasattr(planner, 'reset'):
        planner.reset()
    dt = controller.params.dt
    steps = controller.params.horizon
    record = RunRecord(scenario=scenario.name, outcome=sim.outcome.value, time=0.0)
    trajectory = [sim.state.copy()]
    plan = None
    step = 0
    fallbacks_before = Counter(controller.fallbacks)
    unconverged_before = controller.accepted_unconverged
    while sim.outcome is Outcome.RUNNING:
        if commands_stop_at is not None and step >= commands_stop_at:
            sim.step(dt)
            trajectory.append(sim.state.copy())
            if abs(sim.state[2]) < 1e-6:
                break
            continue
        now = sim.time
        obstacles, ids, motion = perception(sim) if perception else (sim.obstacles, None, true_motion(sim))
        if plan is None or step % replan_every == 0:
            start = time.perf_counter()
            planned = planner.plan(sim.odometry, scenario.goal, obstacles, now, ids=ids,
                                   moving=None if ids is None else np.any(motion.velocities != 0, axis=1))
            record.planner_ms.append((time.perf_counter() - start) * 1e3)
            # The planner found no way to the goal: the run ends once the car stands where it gave up.
            sim.give_up(planned.source == UNREACHABLE)
            plan = planned.plan
        applies = controller.takes_effect(now + command_delay)
        ref = plan.sample(applies, steps, dt)
        start = time.perf_counter()
        out = controller.step(sim.odometry, ref, obstacles, applies, ids=ids, state_time=now,
                              deadline=0.0 if step in deadline_trips else None, motion=motion)
        record.controller_ms.append((time.perf_counter() - start) * 1e3)
        record.solve_ms.append(out.solve_time * 1e3)
        record.iterations.append(out.iterations)
        record.obstacles.append(out.obstacles)
        record.failures += int(out.fallback)
        if command_delay > 0:
            sim.step(command_delay)
        if sim.outcome is not Outcome.RUNNING:
            break
        try:
            sim.command(out.speed, out.yaw_rate)
        except CommandRejected:
            record.rejected_commands += 1
        sim.step(dt - command_delay)
        trajectory.append(sim.state.copy())
        step += 1
    record.outcome = sim.outcome.value
    record.time = sim.time
    record.min_clearance = float(sim.min_clearance)
    if scenario.moving_obstacles:
        record.min_moving_clearance = float(sim.min_moving_clearance)
    record.fallbacks = dict(Counter(controller.fallbacks) - fallbacks_before)
    record.unconverged = controller.accepted_unconverged - unconverged_before
    record.trajectory = np.array(trajectory)
    return record
