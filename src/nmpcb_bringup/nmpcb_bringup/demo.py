"""`nmpcb demo` and `nmpcb robot`: start the graph, watch it, stop it, report.

`run_scenario(GraphRun(...))` is one run of the graph, what `nmpcb demo` and `nmpcb bench graph`
both start: the nodes as processes, a monitor of the simulator's status and diagnostics, and at
the end the bag's offline check, each node's CPU time per control cycle while the car drove
and its peak memory.
"""
from __future__ import annotations

import datetime
import json
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Optional, Sequence, Tuple

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from nmpcb_bringup.graph import CONTROLLER, MANAGED, SIM, GraphChoice, NotInstalled, build_graph
from nmpcb_bringup.launcher import ProcessGroup, crashed, ros_environment
from nmpcb_bringup.procstat import cpu_seconds, peak_rss_mb
from nmpcb_common.config import config_path, profile_path
from nmpcb_common.node import LATCHED_QOS, RELIABLE_QOS
from nmpcb_common.scenario import Scenario, ScenarioError
from nmpcb_sim.generators import FAMILIES, load_scenario, make_scenario

END_STATES = {'goal_reached', 'collision', 'timeout', 'out_of_bounds', 'goal_unreachable', 'struck_while_stopped'}
STARTUP_ALLOWANCE_S = 30.0
# The control period CPU time is counted in (the controller's 10 Hz).
CONTROL_PERIOD_S = 0.1
# The car counts as driving above this speed [m/s]: CPU is counted from then on.
MOVING_SPEED = 0.05
# How long to wait after the end state for the simulator's last diagnostics [s].
FINAL_DIAGNOSTICS_S = 2.0
# The controller and planner are activated (the car may move) once every node is up and no node has joined
# or left for this long [s]. Fast DDS, ROS's default middleware, holds a process's sends for up
# to its shared-memory port check (1 s) when it first reaches another process that way: measured,
# 0.2-0.8 s without a single command in half the runs, 2-4 s after start-up (docs/benchmarks.md).
# A car already driving then is braked by its watchdog.
GRAPH_SETTLE_S = 4.0
# A lifecycle call unanswered this long is followed up by asking the node's state: under load a
# node's answer can be lost (rmw: "failed to send response (timeout)"), and the car would stand
# for ever. Configuring may take 20 s and more (the controller's first OCP build after an
# install), during which the state is asked again: so many unanswered calls in a row fail it.
ANSWER_TIMEOUT_S = 5.0
MAX_UNANSWERED = 12
# The state each transition starts from and leads to.
TRANSITION_STATES = {Transition.TRANSITION_CONFIGURE: (State.PRIMARY_STATE_UNCONFIGURED, State.PRIMARY_STATE_INACTIVE),
                     Transition.TRANSITION_ACTIVATE: (State.PRIMARY_STATE_INACTIVE, State.PRIMARY_STATE_ACTIVE)}


def default_run_dir() -> Path:
    """Return runs/<date>-<time> under the current directory, as ros2 bag names its bags."""
    return Path('runs') / datetime.datetime.now().strftime('%Y%m%d-%H%M%S')


class StatusMonitor:
    """Follows the sim's `sim/status` and the controller's diagnostics from inside the launcher process."""

    def __init__(self, domain_id: int):
        self.context = rclpy.Context()
        # The launcher's own signal handlers stop the graph; rclpy's would take them over.
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('nmpcb_demo_monitor', context=self.context)
        self.status = 'starting'
        self.status_count = 0
        self.controller_values: Dict[str, str] = {}
        self.sim_values: Dict[str, str] = {}
        self.sim_values_count = 0
        self.graph_nodes: frozenset = frozenset()
        self.graph_changed_at = time.monotonic()
        self.node.create_subscription(String, 'sim/status', self._on_status, LATCHED_QOS)
        self.node.create_subscription(DiagnosticArray, 'diagnostics', self._on_diagnostics, RELIABLE_QOS)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _on_status(self, msg: String) -> None:
        self.status = msg.data
        self.status_count += 1

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            node = status.name.split('/')[-1]
            if node == CONTROLLER:
                self.controller_values = {kv.key: kv.value for kv in status.values}
            elif node == SIM:
                self.sim_values = {kv.key: kv.value for kv in status.values}
                self.sim_values_count += 1

    def sim_number(self, key: str) -> Optional[float]:
        """Return a number of the simulator's latest diagnostics (None when it has not reported it)."""
        try:
            return float(self.sim_values[key])
        except (KeyError, ValueError):
            return None

    def controller_fallbacks(self) -> int:
        """Fallbacks the controller counted, whatever their reason (braking is a consequence)."""
        return sum(int(v) for k, v in self.controller_values.items()
                   if k.startswith('fallback_') and k != 'fallback_brake' and v.isdigit())

    def settled(self, nodes: Sequence[str], settle_s: float) -> bool:
        """Whether all `nodes` are in the graph and no node joined or left for `settle_s`."""
        return set(nodes) <= self.graph_nodes and time.monotonic() - self.graph_changed_at >= settle_s

    def _spin(self) -> None:
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
                names = frozenset(name for name, _ in self.node.get_node_names_and_namespaces())
            except Exception:
                if self.context.ok():
                    raise
                return
            if names != self.graph_nodes:
                self.graph_nodes = names
                self.graph_changed_at = time.monotonic()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=2.0)


class Activation:
    """The lifecycle manager's part: configure the managed nodes at once, activate them once the graph settled.

    The controller first, then the planner: the planner's watch for progress towards the goal
    runs from its activation, and a controller still building its solver (the first run after an
    install: 20 s and more) would make a car that never moved look stuck. Until then the
    controller commands a stop every period (it is inactive). A call whose answer does not come
    within ANSWER_TIMEOUT_S is followed by get_state: the node already there counts as done, one
    still where it started is asked again.
    """

    def __init__(self, monitor: StatusMonitor, managed: Sequence[str], nodes: Sequence[str]):
        self.monitor = monitor
        self.nodes = list(nodes)
        node = monitor.node
        self.clients = {name: node.create_client(ChangeState, f'{name}/change_state') for name in managed}
        self.state_clients = {name: node.create_client(GetState, f'{name}/get_state') for name in managed}
        self.transitions = [(name, Transition.TRANSITION_CONFIGURE) for name in managed] + \
                           [(name, Transition.TRANSITION_ACTIVATE) for name in managed]
        self.pending = None             # (client, future, when sent) of the call waiting for its answer
        self.unanswered = 0             # calls in a row whose answer did not come
        self.started = time.monotonic()
        self.active_after_s: Dict[str, float] = {}      # each node's, once active
        self.failed = ''

    def poll(self) -> None:
        if self.pending is not None and not self._answered():
            return
        if not self.transitions:
            return
        name, transition = self.transitions[0]
        if not self.clients[name].service_is_ready():
            return
        if transition == Transition.TRANSITION_ACTIVATE and not self.monitor.settled(self.nodes, GRAPH_SETTLE_S):
            return
        request = ChangeState.Request()
        request.transition.id = transition
        self._send(self.clients[name], request)

    def _send(self, client, request) -> None:
        self.pending = (client, client.call_async(request), time.monotonic())

    def _answered(self) -> bool:
        """Take the pending call's answer, or follow it up when it is late; whether the next transition may go."""
        client, future, sent = self.pending
        name, transition = self.transitions[0]
        if not future.done():
            if time.monotonic() - sent < ANSWER_TIMEOUT_S:
                return False
            client.remove_pending_request(future)
            self.unanswered += 1
            if self.unanswered >= MAX_UNANSWERED:
                self._fail(f'{name} did not answer {self.unanswered} lifecycle calls in a row; the car stays stopped')
            else:
                self._send(self.state_clients[name], GetState.Request())
            return False
        self.pending, self.unanswered = None, 0
        response = future.result()
        start, end = TRANSITION_STATES[transition]
        if isinstance(response, GetState.Response):
            state = response.current_state.id
            if state == start:
                return True                         # the call never reached it: ask again
            if state != end:
                self._send(self.state_clients[name], GetState.Request())   # still on its way
                return False
        elif response is None or not response.success:
            step = 'configure' if transition == Transition.TRANSITION_CONFIGURE else 'activate'
            self._fail(f'{name} refused to {step} (its log says why); the car stays stopped')
            return False
        self.transitions.pop(0)
        if transition == Transition.TRANSITION_ACTIVATE:
            self.active_after_s[name] = time.monotonic() - self.started
        return True

    def _fail(self, why: str) -> None:
        self.failed, self.pending = why, None
        print(f'nmpcb: {why}', file=sys.stderr)
        self.transitions.clear()


def _prepare_scenario(spec: str, seed: int, out: Path) -> tuple:
    if spec in FAMILIES:
        scenario = make_scenario(spec, seed)
        path = out / f'{scenario.name}.yaml'
        scenario.dump(path)
        return scenario, str(path)
    return load_scenario(spec), spec


def _check_bag(bag: Path, config: Path, scenario, out: Path, plots: bool) -> dict:
    """`nmpcb check` on the bag the run wrote; its verdict goes into the run summary."""
    from nmpcb_bag.check import CheckLimits, run_check, vehicle_from_config
    from nmpcb_bag.reader import BagError
    limits = CheckLimits(goal_tolerance=scenario.goal_tolerance) if scenario else CheckLimits()
    try:
        result, _ = run_check(bag, vehicle_from_config(config), out, limits, plots=plots)
    except BagError as err:
        return {'passed': False, 'failures': [f'bag unreadable: {err}']}
    return {k: result.get(k) for k in ('passed', 'failures', 'min_clearance_m', 'control_rate_hz',
                                       'missed_cycles', 'solve_ms', 'scan_to_command_ms', 'speed_response', 'plots')}


@dataclass
class GraphRun:
    """One run of the graph: the nodes `choice` names, on `scenario` when the simulator runs."""

    choice: GraphChoice
    scenario: Optional[Scenario]         # None: no simulator (`nmpcb robot`)
    out: Path                            # logs, bag, check.json and plots, summary.json
    scenario_ref: str = ''               # what the simulator loads (default: the scenario dumped to out)
    domain_id: Optional[int] = None      # default: the environment's (42 unless set)
    cpus: Optional[Tuple[int, ...]] = None
    quiet: bool = False                  # node output to the log files only
    plots: bool = True


def _cpu_now(group: ProcessGroup) -> Dict[str, Optional[float]]:
    return {name: cpu_seconds(proc.pid) for name, proc in group.processes.items()}


def run_scenario(run: GraphRun) -> dict:
    """Start the graph, wait for an end state (or Ctrl-C, or a node dying), stop it; the summary.

    NotInstalled when a node's package is missing.
    """
    with_sim = run.scenario is not None
    choice = run.choice
    out = run.out
    out.mkdir(parents=True, exist_ok=True)
    if with_sim:
        scenario_ref = run.scenario_ref
        if not scenario_ref:
            scenario_ref = str(out / f'{run.scenario.name}.yaml')
            run.scenario.dump(Path(scenario_ref))
        choice.sim_parameters = {**(choice.sim_parameters or {}), 'scenario': scenario_ref}
    specs = build_graph(choice, with_sim)
    managed = [name for name in MANAGED if name in {s.name for s in specs}]
    for spec in specs:
        spec.cpus = run.cpus
        if spec.name in managed:
            spec.parameters['autostart'] = False      # Activation brings it up
    env = ros_environment(domain_id=run.domain_id)
    if not run.quiet:
        print(f'nmpcb: ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]} '
              f'ROS_AUTOMATIC_DISCOVERY_RANGE={env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}; '
              f'nodes: {", ".join(s.name for s in specs)}; output: {out}', file=sys.stderr)
    summary: dict = {'config': str(choice.config), 'profile': str(choice.profile) if choice.profile else None,
                     'nodes': [s.name for s in specs], 'output': str(out)}
    monitor = StatusMonitor(int(env['ROS_DOMAIN_ID']))
    activation = Activation(monitor, managed, [s.name for s in specs])
    # (wall time, each node's CPU seconds) when the car first moved.
    driving: Optional[Tuple[float, Dict[str, Optional[float]]]] = None
    output = open(out / 'graph.log', 'w') if run.quiet else sys.stdout
    with ProcessGroup(env, output=output, log_dir=out) as group, group.stopped_by_signals():
        for spec in specs:
            group.start(spec)
        limit = (run.scenario.time_limit + STARTUP_ALLOWANCE_S) if with_sim else float('inf')

        def done() -> bool:
            nonlocal driving
            activation.poll()
            if not with_sim:
                return False
            speed = monitor.sim_number('speed_mps')
            if driving is None and speed is not None and abs(speed) > MOVING_SPEED:
                driving = (time.monotonic(), _cpu_now(group))
            return monitor.status in END_STATES
        try:
            group.wait(done, timeout=limit)
        except KeyboardInterrupt:
            pass                # the group keeps that a signal came (`signalled`)
        ended = (time.monotonic(), _cpu_now(group))
        rss = {name: peak_rss_mb(proc.pid) for name, proc in group.processes.items()}
        if with_sim and monitor.status in END_STATES and not group.signalled:
            # The simulator's diagnostics of the end state: time, clearance, watchdog brakes.
            seen = monitor.sim_values_count
            try:
                group.wait(lambda: monitor.sim_values_count > seen
                           and monitor.sim_values.get('outcome') == monitor.status, timeout=FINAL_DIAGNOSTICS_S)
            except KeyboardInterrupt:
                pass
        died_early = group.dead()
        exit_codes = group.stop()
    if run.quiet:
        output.close()
    summary['controller_active_after_s'] = activation.active_after_s.get(CONTROLLER)
    summary['active_after_s'] = activation.active_after_s
    if activation.failed:
        summary['activation_failed'] = activation.failed
    if with_sim:
        summary['outcome'] = monitor.status
        summary['time_to_goal_s'] = monitor.sim_number('run_time_s') if monitor.status == 'goal_reached' else None
        summary['run_time_s'] = monitor.sim_number('run_time_s')
        summary['min_clearance_m'] = monitor.sim_number('min_clearance_m')
        summary['moving_min_clearance_m'] = monitor.sim_number('moving_min_clearance_m')   # None without walkers
        summary['watchdog_stops'] = monitor.sim_number('watchdog_stops')
    monitor.close()
    if driving is not None and ended[0] > driving[0]:
        cycles = (ended[0] - driving[0]) / CONTROL_PERIOD_S
        summary['cpu_ms_per_cycle'] = {name: 1e3 * (ended[1][name] - driving[1][name]) / cycles
                                       for name in ended[1] if ended[1][name] is not None
                                       and driving[1].get(name) is not None}
        summary['driving_s'] = ended[0] - driving[0]
    failed_nodes = crashed(exit_codes)
    if died_early:
        failed_nodes.update({n: c for n, c in died_early.items() if n not in failed_nodes and c != 0})
    summary.update({'exit_codes': exit_codes, 'crashed': failed_nodes, 'peak_rss_mb': rss,
                    'graph_peak_rss_mb': sum(v for v in rss.values() if v), 'interrupted': group.signalled})
    if choice.record_dir is not None and choice.record_dir.exists():
        summary['check'] = _check_bag(choice.record_dir, choice.config, run.scenario, out, run.plots)
    (out / 'summary.json').write_text(json.dumps(summary, indent=2))
    return summary


def run_graph(args, with_sim: bool) -> int:
    """Run `nmpcb demo` (with the simulator) or `nmpcb robot`; the exit code."""
    out = Path(args.out) if args.out else default_run_dir()
    out.mkdir(parents=True, exist_ok=True)
    try:
        config = config_path(args.config)
        profile = profile_path(args.profile) if args.profile else None
    except FileNotFoundError as err:
        print(f'nmpcb: {err}', file=sys.stderr)
        return 2
    scenario, scenario_ref = None, ''
    if with_sim:
        try:
            scenario, scenario_ref = _prepare_scenario(args.scenario, args.seed, out)
        except ScenarioError as err:
            print(f'nmpcb: {err}', file=sys.stderr)
            return 2
    choice = GraphChoice(config=config, planner=args.planner, controller=args.controller,
                         perception=not args.ground_truth,
                         record_dir=None if args.no_record else out / 'bag',
                         sim_parameters={'seed': args.seed}, ackermann_adapter=args.ackermann_adapter,
                         profile=profile, view=args.view)
    try:
        summary = run_scenario(GraphRun(choice, scenario, out, scenario_ref=scenario_ref))
    except NotInstalled as err:
        print(err, file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=2))
    print(f'nmpcb: bag {choice.record_dir}, plots and check.json in {out}', file=sys.stderr)
    if summary['interrupted']:
        return 130
    if summary['crashed']:
        print(f'nmpcb: node(s) crashed: {summary["crashed"]}', file=sys.stderr)
        return 1
    if with_sim:
        checked = summary.get('check', {}).get('passed', True)
        return 0 if summary.get('outcome') == 'goal_reached' and checked else 1
    return 0
