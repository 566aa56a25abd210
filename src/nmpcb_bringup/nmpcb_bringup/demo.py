"""`nmpcb demo` and `nmpcb robot`: start the graph, watch it, stop it, report."""
from __future__ import annotations

import datetime
import json
import sys
import threading
from pathlib import Path
from typing import Dict, Optional

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String

from nmpcb_bringup.graph import CONTROLLER, GraphChoice, NotInstalled, build_graph
from nmpcb_bringup.launcher import ProcessGroup, crashed, ros_environment
from nmpcb_common.config import config_path
from nmpcb_common.node import LATCHED_QOS, RELIABLE_QOS
from nmpcb_common.scenario import ScenarioError
from nmpcb_sim.generators import FAMILIES, load_scenario, make_scenario

END_STATES = {'goal_reached', 'collision', 'timeout', 'out_of_bounds'}
STARTUP_ALLOWANCE_S = 30.0


def default_run_dir() -> Path:
    """runs/<date>-<time> under the current directory, as ros2 bag names its bags."""
    return Path('runs') / datetime.datetime.now().strftime('%Y%m%d-%H%M%S')


def _proc_status_mb(pid: int, field: str) -> Optional[float]:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith(field + ':'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def peak_rss_mb(pid: int) -> Optional[float]:
    """Peak resident memory (VmHWM) of a live process, in MiB."""
    return _proc_status_mb(pid, 'VmHWM')


def resident_mb(pid: int) -> Optional[float]:
    """Return the current resident memory (VmRSS) of a live process, in MiB."""
    return _proc_status_mb(pid, 'VmRSS')


class StatusMonitor:
    """Follows the sim's `sim/status` and the controller's diagnostics from inside the launcher process."""

    def __init__(self, domain_id: int):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('nmpcb_demo_monitor', context=self.context)
        self.status = 'starting'
        self.status_count = 0
        self.controller_values: Dict[str, str] = {}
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
            if status.name.split('/')[-1] == CONTROLLER:
                self.controller_values = {kv.key: kv.value for kv in status.values}

    def controller_fallbacks(self) -> int:
        """Fallbacks the controller counted, whatever their reason (braking is a consequence)."""
        return sum(int(v) for k, v in self.controller_values.items()
                   if k.startswith('fallback_') and k != 'fallback_brake' and v.isdigit())

    def _spin(self) -> None:
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:
                if self.context.ok():
                    raise

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=2.0)


def _prepare_scenario(spec: str, seed: int, out: Path) -> tuple:
    if spec in FAMILIES:
        scenario = make_scenario(spec, seed)
        path = out / f'{scenario.name}.yaml'
        scenario.dump(path)
        return scenario, str(path)
    return load_scenario(spec), spec


def _check_bag(bag: Path, config: Path, scenario, out: Path) -> dict:
    """`nmpcb check` on the bag the run wrote; its verdict goes into the run summary."""
    from nmpcb_bag.check import CheckLimits, run_check, vehicle_from_config
    from nmpcb_bag.reader import BagError
    limits = CheckLimits(goal_tolerance=scenario.goal_tolerance) if scenario else CheckLimits()
    try:
        result, _ = run_check(bag, vehicle_from_config(config), out, limits)
    except BagError as err:
        return {'passed': False, 'failures': [f'bag unreadable: {err}']}
    return {k: result.get(k) for k in ('passed', 'failures', 'min_clearance_m', 'control_rate_hz',
                                       'missed_cycles', 'solve_ms', 'scan_to_command_ms', 'plots')}


def run_graph(args, with_sim: bool) -> int:
    out = Path(args.out) if args.out else default_run_dir()
    out.mkdir(parents=True, exist_ok=True)
    try:
        config = config_path(args.config)
    except FileNotFoundError as err:
        print(f'nmpcb: {err}', file=sys.stderr)
        return 2
    sim_parameters: Dict[str, object] = {'seed': args.seed}
    scenario = None
    if with_sim:
        try:
            scenario, scenario_ref = _prepare_scenario(args.scenario, args.seed, out)
        except ScenarioError as err:
            print(f'nmpcb: {err}', file=sys.stderr)
            return 2
        sim_parameters['scenario'] = scenario_ref
    choice = GraphChoice(config=config, planner=args.planner, controller=args.controller,
                         perception=not args.ground_truth,
                         record_dir=None if args.no_record else out / 'bag',
                         sim_parameters=sim_parameters, ackermann_adapter=args.ackermann_adapter)
    try:
        specs = build_graph(choice, with_sim)
    except NotInstalled as err:
        print(err, file=sys.stderr)
        return 2
    env = ros_environment()
    print(f'nmpcb: ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]} '
          f'ROS_AUTOMATIC_DISCOVERY_RANGE={env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}; '
          f'nodes: {", ".join(s.name for s in specs)}; output: {out}', file=sys.stderr)
    summary = {'config': str(config), 'nodes': [s.name for s in specs], 'output': str(out)}
    monitor = StatusMonitor(int(env['ROS_DOMAIN_ID'])) if with_sim else None
    interrupted = False
    rss: Dict[str, Optional[float]] = {}
    with ProcessGroup(env, log_dir=out) as group:
        for spec in specs:
            group.start(spec)
        limit = (scenario.time_limit + STARTUP_ALLOWANCE_S) if scenario else float('inf')
        try:
            if monitor is not None:
                group.wait(lambda: monitor.status in END_STATES, timeout=limit)
            else:
                group.wait(lambda: False, timeout=limit)
        except KeyboardInterrupt:
            interrupted = True
        rss = {name: peak_rss_mb(proc.pid) for name, proc in group.processes.items()}
        died_early = group.dead()
        exit_codes = group.stop()
    if monitor is not None:
        summary['outcome'] = monitor.status
        monitor.close()
    failed_nodes = crashed(exit_codes)
    if died_early:
        failed_nodes.update({n: c for n, c in died_early.items() if n not in failed_nodes and c != 0})
    summary.update({'exit_codes': exit_codes, 'crashed': failed_nodes, 'peak_rss_mb': rss,
                    'graph_peak_rss_mb': sum(v for v in rss.values() if v), 'interrupted': interrupted})
    if choice.record_dir is not None and choice.record_dir.exists():
        summary['check'] = _check_bag(choice.record_dir, config, scenario, out)
    (out / 'summary.json').write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    print(f'nmpcb: bag {choice.record_dir}, plots and check.json in {out}', file=sys.stderr)
    if interrupted:
        return 130
    if failed_nodes:
        print(f'nmpcb: node(s) crashed: {failed_nodes}', file=sys.stderr)
        return 1
    if with_sim:
        checked = summary.get('check', {}).get('passed', True)
        return 0 if summary.get('outcome') == 'goal_reached' and checked else 1
    return 0
