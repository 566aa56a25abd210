"""`nmpcb check BAG`: recompute from a recorded run whether it was safe and on time.

Judged from the recording alone: the car's true footprint (vehicle parameters of the config)
along its true track where the sim recorded one (`sim/ground_truth_odom`: the odometry may drift
from it), else along the odometry, against the ground-truth obstacles when the sim recorded them
(`sim/ground_truth`), else against what perception published at the time (`obstacles`), and
against the moving obstacles (walkers) where the sim recorded them at each scan
(`sim/ground_truth_moving`), moved between two recordings as they walk; the goal from
`goal_pose`, reached as the sim judges it, by the odometry (the goal's frame); the control rate
from `cmd_vel`; solve times and fallbacks from the controller's `diagnostics`; command limits
from `cmd_vel`; the car's speed response (dead time, lag, odometry scale: nmpcb_common.response)
from `cmd_vel` against `odom`. A first contact with a walker while the car stood (slower than
`stopped_contact_speed`) is `struck_while_stopped`, apart from a `collision` (the car drove
into something).

Command times are when the controller sent them (the TwistStamped stamp), not when the recorder
received them: a recorder that falls behind must not show up as a gap in control. Whether the
driver's watchdog braked is the driver's own count (`watchdog_stops` in the sim's diagnostics)
where the bag has it; otherwise it is estimated from the gaps between commands.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from nmpcb_common.geometry import ConvexPolygon
from nmpcb_common.obstacles import MovingRectangleClearance, RectangleClearance
from nmpcb_common.response import identify
from nmpcb_common.vehicle import VehicleParams

CONTROLLER_NODE = 'mpc_controller'
DRIVER_NODE = 'ackermann_sim'
TOPICS = ['odom', 'sim/ground_truth_odom', 'cmd_vel', 'sim/ground_truth', 'sim/ground_truth_moving', 'obstacles',
          'goal_pose', 'plan', 'sim/status', 'diagnostics']


@dataclass
class RunRecord:
    """What a bag says about a run, as plain arrays (times in seconds from the bag's start)."""

    odom: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))        # t, x, y, yaw, v
    true_odom: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))   # the same, where the car truly was
    commands: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))    # t sent, v, yaw rate
    ground_truth: List[ConvexPolygon] = field(default_factory=list)
    perceived: List[Tuple[float, List[ConvexPolygon]]] = field(default_factory=list)
    # The walkers where the sim had them at each scan: t, (id, polygon) of each.
    moving: List[Tuple[float, List[Tuple[int, ConvexPolygon]]]] = field(default_factory=list)
    # When each obstacle set was sent (its publisher's stamp where the bag has it, else when it
    # was recorded), and the stamp of the scan it came from.
    obstacle_stamps: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    goal: Optional[np.ndarray] = None
    plans: List[Tuple[float, np.ndarray]] = field(default_factory=list)       # t, (n, 2) xy
    sim_outcome: Optional[str] = None
    solve_times: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # t, seconds
    controller_values: Dict[str, str] = field(default_factory=dict)
    driver_values: Dict[str, str] = field(default_factory=dict)
    problems: List[str] = field(default_factory=list)


@dataclass(frozen=True)
class CheckLimits:
    goal_tolerance: float = 1.0
    control_rate: float = 10.0
    # A gap in commands longer than the driver's watchdog means the car braked on its own.
    watchdog: float = 0.2
    min_clearance: float = 0.0
    solve_deadline: float = 0.1
    speed_tolerance: float = 0.05
    # Slower than this (odometry), and told to stand, the car has nothing for a watchdog to brake.
    standstill_speed: float = 0.05
    # Slower than this (true speed), the car stood when a walker touched it (the sim's
    # sim.stopped_contact_speed).
    stopped_contact_speed: float = 0.05


def _diag_values(msg) -> Dict[str, Dict[str, str]]:
    return {s.name.split('/')[-1]: {kv.key: kv.value for kv in s.values} for s in msg.status}


def load_run(bag_path: Path) -> RunRecord:
    """Read a bag (folder or lone .mcap) into a RunRecord; BagError on a bag that cannot be read."""
    from nmpcb_bag.reader import Bag
    from nmpcb_common.marker_cdr import MalformedMessage, decode_obstacles
    from nmpcb_common.msgconv import quaternion_to_yaw, stamp_to_seconds

    bag = Bag(bag_path)
    present = [t for t in TOPICS if t in bag.topics or '/' + t in bag.topics]
    record = RunRecord()
    tracks = {'odom': [], 'sim/ground_truth_odom': []}
    commands, solve_times, obstacle_stamps = [], [], []
    t0 = None
    for raw, msg in bag.decoded_raw(present):
        t0 = raw.log_time_ns if t0 is None else t0
        t = (raw.log_time_ns - t0) * 1e-9
        topic = raw.topic.lstrip('/')
        if topic in tracks:
            p = msg.pose.pose
            tracks[topic].append([t, p.position.x, p.position.y, quaternion_to_yaw(p.orientation),
                                  msg.twist.twist.linear.x])
        elif topic == 'cmd_vel':
            twist = getattr(msg, 'twist', msg)
            header = getattr(msg, 'header', None)     # TwistStamped: when the controller sent it
            stamped = header is not None and (header.stamp.sec or header.stamp.nanosec)
            sent = stamp_to_seconds(header.stamp) - t0 * 1e-9 if stamped else t
            commands.append([sent, twist.linear.x, twist.angular.z])
        elif topic in ('sim/ground_truth', 'sim/ground_truth_moving', 'obstacles'):
            try:
                obstacles = decode_obstacles(raw.data)
            except MalformedMessage as err:
                record.problems.append(f'{raw.topic} at {raw.log_time_ns} ns: {err}')
                continue
            polygons = [p for _, p in obstacles.polygons]
            if topic == 'sim/ground_truth':
                record.ground_truth = polygons
                continue
            if topic == 'sim/ground_truth_moving':
                record.moving.append((t, list(obstacles.polygons)))
                continue
            record.perceived.append((t, polygons))
            if obstacles.stamp is not None:
                sent = (raw.publish_time_ns - t0) * 1e-9 if raw.publish_time_ns else t
                sec, nanosec = obstacles.stamp
                obstacle_stamps.append([sent, sec + nanosec * 1e-9 - t0 * 1e-9])
        elif topic == 'goal_pose':
            record.goal = np.array([msg.pose.position.x, msg.pose.position.y,
                                    quaternion_to_yaw(msg.pose.orientation)])
        elif topic == 'plan':
            xy = np.array([[ps.pose.position.x, ps.pose.position.y] for ps in msg.poses]).reshape(-1, 2)
            record.plans.append((t, xy))
        elif topic == 'sim/status':
            record.sim_outcome = msg.data
        elif topic == 'diagnostics':
            by_node = _diag_values(msg)
            values = by_node.get(CONTROLLER_NODE)
            if values is not None:
                record.controller_values = values
                if 'solve_time_ms' in values:
                    solve_times.append([t, float(values['solve_time_ms']) * 1e-3])
            record.driver_values = by_node.get(DRIVER_NODE, record.driver_values)
    record.odom = np.array(tracks['odom']).reshape(-1, 5)
    record.true_odom = np.array(tracks['sim/ground_truth_odom']).reshape(-1, 5)
    record.commands = np.array(sorted(commands)).reshape(-1, 3)
    record.solve_times = np.array(solve_times).reshape(-1, 2)
    record.obstacle_stamps = np.array(obstacle_stamps).reshape(-1, 2)
    record.problems = list(bag.problems) + record.problems
    return record


def true_track(record: RunRecord) -> np.ndarray:
    """Return where the car truly was (rows: t, x, y, yaw, v): the sim's truth where recorded, else the odometry."""
    return record.true_odom if len(record.true_odom) else record.odom


def _clearances(record: RunRecord, vehicle: VehicleParams) -> Tuple[np.ndarray, str]:
    track = true_track(record)
    if record.ground_truth:
        source = 'ground_truth'
        sets, index = [record.ground_truth], np.zeros(len(track), dtype=int)
    elif record.perceived:
        source = 'perceived'
        times = np.array([t for t, _ in record.perceived])
        sets = [obstacles for _, obstacles in record.perceived] + [[]]
        index = np.searchsorted(times, track[:, 0], side='right') - 1     # -1: before the first set
    else:
        return np.full(len(track), np.inf), 'none'
    queries = {}
    out = np.empty(len(track))
    for k, ((_, x, y, yaw, _), i) in enumerate(zip(track, index.tolist())):
        if i not in queries:
            queries[i] = RectangleClearance(sets[i])
        out[k] = queries[i](vehicle.footprint_centre(x, y, yaw), yaw, vehicle.length, vehicle.width)
    return out, source


def _moving_clearances(record: RunRecord, vehicle: VehicleParams) -> np.ndarray:
    """Return the true footprint's clearance to the walkers along the true track (inf where none were recorded).

    Walkers only translate: between two recorded sets a walker found in both (by id, with as
    many vertices) is moved along the straight line from one to the other, so that sets
    recorded with each scan judge the track at its own times.
    """
    track = true_track(record)
    out = np.full(len(track), np.inf)
    if not record.moving or not len(track):
        return out
    times = np.array([t for t, _ in record.moving])
    index = np.clip(np.searchsorted(times, track[:, 0], side='right') - 1, 0, len(times) - 1)
    for i in np.unique(index).tolist():
        walkers = record.moving[i][1]
        if not walkers:
            continue
        later = dict(record.moving[i + 1][1]) if i + 1 < len(times) else {}
        span = times[i + 1] - times[i] if i + 1 < len(times) else np.inf
        shift = np.array([later[j].centroid - p.centroid if j in later and len(later[j].vertices) == len(p.vertices)
                          else np.zeros(2) for j, p in walkers])
        clearance = MovingRectangleClearance([p for _, p in walkers])
        for k in np.flatnonzero(index == i).tolist():
            t, x, y, yaw, _ = track[k]
            part = float(np.clip((t - times[i]) / span, 0.0, 1.0))
            out[k] = clearance(vehicle.footprint_centre(x, y, yaw), yaw, vehicle.length, vehicle.width, part * shift)
    return out


def scan_to_command_latency(record: RunRecord) -> np.ndarray:
    """For each perceived obstacle set, the time from its scan's stamp to the next command.

    The time runs to the first command sent after the set was sent (seconds). Both are the
    publishers' own stamps: a recorder that receives late (it runs niced) does not move them.
    Needs the sim's or the driver's clock to match the recorder's.
    """
    if not len(record.obstacle_stamps) or not len(record.commands):
        return np.zeros(0)
    sent, scan_stamps = record.obstacle_stamps.T
    index = np.searchsorted(record.commands[:, 0], sent, side='right')
    # Only while the controller drives: sets that came before its first command to move (the
    # car standing while the graph comes up) or after its last command were never acted on.
    used = (index > first_move_index(record.commands)) & (index < len(record.commands))
    return record.commands[index[used], 0] - scan_stamps[used]


def first_move_index(commands: np.ndarray) -> int:
    """Index of the first command (rows: time, speed, yaw rate) that told the car to move; len if none."""
    moving = np.flatnonzero(commands[:, 1] != 0.0)
    return int(moving[0]) if len(moving) else len(commands)


def check_run(record: RunRecord, vehicle: VehicleParams, limits: CheckLimits = CheckLimits()) -> dict:
    failures: List[str] = []
    result: dict = {'problems': record.problems, 'sim_outcome': record.sim_outcome}
    if len(record.odom) == 0:
        failures.append('no odometry recorded')
        result.update(passed=False, failures=failures)
        return result
    static, source = _clearances(record, vehicle)
    moving = _moving_clearances(record, vehicle)
    clear = np.minimum(static, moving)
    result['obstacles_source'] = source
    # None (JSON null) when there was nothing to be near.
    result['min_clearance_m'] = float(clear.min()) if np.isfinite(clear.min()) else None
    result['moving_min_clearance_m'] = float(moving.min()) if record.moving and np.isfinite(moving.min()) else None
    contact = clear <= 0.0
    # Who touched whom, from the first contact: a walker reaching a car that stands struck it.
    first = int(np.argmax(contact))
    struck = bool(contact.any() and static[first] > 0.0
                  and abs(true_track(record)[first, 4]) < limits.stopped_contact_speed)
    result['collision'] = bool(contact.any()) and not struck
    result['struck_while_stopped'] = struck
    if struck:
        result['first_struck_s'] = float(true_track(record)[first, 0])
        failures.append(f'struck while stopped by a moving obstacle at t={result["first_struck_s"]:.2f} s')
    elif contact.any():
        result['first_collision_s'] = float(true_track(record)[first, 0])
        failures.append(f'collision at t={result["first_collision_s"]:.2f} s ({source} obstacles'
                        + (', moving ones' if record.moving else '') + ')')
    elif clear.min() < limits.min_clearance:
        failures.append(f'clearance {clear.min():.3f} m below {limits.min_clearance} m')

    if record.goal is not None:
        distances = np.hypot(*(record.odom[:, 1:3] - record.goal[:2]).T)
        result['final_distance_to_goal_m'] = float(distances[-1])
        result['closest_to_goal_m'] = float(distances.min())
        # Reached as the sim judges it: the rear axle came within the tolerance.
        result['goal_reached'] = bool(distances.min() <= limits.goal_tolerance)
        if not result['goal_reached']:
            failures.append(f'goal not reached: {distances.min():.2f} m away at the closest')
    else:
        result['goal_reached'] = None
        failures.append('no goal_pose recorded')
    if record.sim_outcome not in (None, 'goal_reached'):
        failures.append(f'simulator reported {record.sim_outcome}')

    cmds = record.commands
    result['commands'] = len(cmds)
    if len(cmds) >= 2:
        gaps = np.diff(cmds[:, 0])
        period = 1.0 / limits.control_rate
        result['control_rate_hz'] = float((len(cmds) - 1) / (cmds[-1, 0] - cmds[0, 0]))
        result['max_command_gap_s'] = float(gaps.max())
        # Counted while the controller drives, as the latency.
        driving_gaps = gaps[first_move_index(cmds):]
        result['missed_cycles'] = int(np.sum(np.floor(driving_gaps / period + 0.5) - 1).clip(min=0))
        # A gap while the car stands, told to stand, brakes nothing.
        odom_speed = np.interp(cmds[:-1, 0], record.odom[:, 0], record.odom[:, 4])
        moving = (cmds[:-1, 1] != 0.0) | (np.abs(odom_speed) > limits.standstill_speed)
        result['watchdog_gaps'] = int(np.sum((gaps > limits.watchdog) & moving))
        # Where the longest gap began, and how fast the car went then.
        longest = int(np.argmax(gaps))
        at = cmds[longest, 0]
        speed_then = float(odom_speed[longest])
        where = f'longest command gap {gaps.max():.3f} s, from {at:.1f} s into the bag, at {speed_then:.1f} m/s'
        driver_stops = record.driver_values.get('watchdog_stops', '')
        if driver_stops.isdigit():
            result['driver_watchdog_stops'] = int(driver_stops)
            if int(driver_stops):
                failures.append(f"the driver's watchdog braked {driver_stops} times ({where})")
        elif result['watchdog_gaps']:
            failures.append(f'{result["watchdog_gaps"]} command gaps longer than the {limits.watchdog} s '
                            f'watchdog ({where})')
        speed, yaw_rate = cmds[:, 1], cmds[:, 2]
        tol = limits.speed_tolerance
        over_speed = (speed > vehicle.max_speed + tol) | (speed < vehicle.min_speed - tol)
        with np.errstate(divide='ignore', invalid='ignore'):
            steer = np.where(np.abs(speed) > 1e-3, np.arctan(yaw_rate * vehicle.wheelbase / speed), 0.0)
        over_steer = np.abs(steer) > vehicle.max_steer + 1e-3
        non_finite = ~np.isfinite(cmds[:, 1:]).all(axis=1)
        result['limit_violations'] = {'speed': int(over_speed.sum()), 'steering': int(over_steer.sum()),
                                      'non_finite': int(non_finite.sum())}
        if over_speed.any() or over_steer.any() or non_finite.any():
            failures.append(f'command limits violated: {result["limit_violations"]}')
        response = identify(cmds[:, 0], cmds[:, 1], record.odom[:, 0], record.odom[:, 4], vehicle.max_accel)
        result['speed_response'] = response.as_dict() if response is not None else None
    else:
        failures.append('fewer than two cmd_vel messages recorded')

    latency = scan_to_command_latency(record)
    if latency.size:
        result['scan_to_command_ms'] = {'median': float(np.median(latency) * 1e3),
                                        'p99': float(np.percentile(latency, 99) * 1e3),
                                        'max': float(latency.max() * 1e3), 'samples': int(latency.size)}
    if len(record.solve_times):
        ms = record.solve_times[:, 1] * 1e3
        result['solve_ms'] = {'median': float(np.median(ms)), 'p95': float(np.percentile(ms, 95)),
                              'max': float(ms.max()), 'samples': int(len(ms))}
        late = int(np.sum(record.solve_times[:, 1] > limits.solve_deadline))
        result['solves_over_deadline'] = late
    fallbacks = {k: int(v) for k, v in record.controller_values.items()
                 if k.startswith('fallback') and v.lstrip('-').isdigit()}
    result['fallbacks'] = fallbacks
    result['failures'] = failures
    result['passed'] = not failures
    return result


def plot_run(record: RunRecord, vehicle: VehicleParams, out_dir: Path,
             limits: CheckLimits = CheckLimits()) -> List[Path]:
    """Plot the paper's Fig. 4 and Fig. 5 of a run, as PNG.

    Fig. 4 is the trajectory, obstacles and reference; Fig. 5 the per-step computation time
    against the 0.1 s line.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, ax = plt.subplots(figsize=(7, 7))
    obstacles = record.ground_truth or (record.perceived[-1][1] if record.perceived else [])
    for poly in obstacles:
        ax.fill(*poly.vertices.T, color='black', alpha=0.8)
    # Each walker's way (its centre), and where it was last.
    walkers: Dict[int, list] = {}
    for _, now in record.moving:
        for j, poly in now:
            walkers.setdefault(j, []).append(poly)
    for polys in walkers.values():
        ax.plot(*np.array([p.centroid for p in polys]).T, color='tab:red', lw=0.8, ls=':')
        ax.fill(*polys[-1].vertices.T, color='tab:red', alpha=0.6)
    for _, xy in record.plans[::10]:
        ax.plot(*xy.T, color='tab:orange', lw=0.8, alpha=0.6)
    track = true_track(record)
    if len(track):
        ax.plot(track[:, 1], track[:, 2], color='tab:blue', lw=1.5, label='rear-axle track')
        step = max(1, len(track) // 40)
        for _, x, y, yaw, _ in track[::step]:
            ax.fill(*vehicle.footprint(x, y, yaw).vertices.T, facecolor='none', edgecolor='gold', lw=0.7)
    if len(record.true_odom) and len(record.odom):
        ax.plot(record.odom[:, 1], record.odom[:, 2], color='tab:blue', lw=0.8, ls='--', label='odometry')
    if record.goal is not None:
        ax.plot(*record.goal[:2], marker='*', color='tab:green', ms=14, label='goal')
    ax.set_aspect('equal')
    ax.set_xlabel('x [m] (odom)')
    ax.set_ylabel('y [m] (odom)')
    ax.plot([], [], color='tab:orange', label='reference (plan)')
    ax.legend(loc='best')
    ax.set_title('Trajectory, footprint and obstacles (cf. paper Fig. 4)')
    path = out_dir / 'trajectory.png'
    fig.savefig(path, dpi=120, bbox_inches='tight')
    plt.close(fig)
    paths.append(path)

    fig, ax = plt.subplots(figsize=(8, 3.5))
    if len(record.solve_times):
        ax.plot(record.solve_times[:, 0], record.solve_times[:, 1], lw=0.8, label='controller solve time')
    ax.axhline(1.0 / limits.control_rate, color='red', ls='--',
               label=f'{1.0 / limits.control_rate:.1f} s (control period)')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('computation time [s]')
    ax.set_yscale('log')
    ax.legend(loc='best')
    ax.set_title('Per-step computation time (cf. paper Fig. 5)')
    path = out_dir / 'computation_time.png'
    fig.savefig(path, dpi=120, bbox_inches='tight')
    plt.close(fig)
    paths.append(path)
    return paths


def run_check(bag: Path, vehicle: VehicleParams, out_dir: Optional[Path], limits: CheckLimits,
              plots: bool = True) -> Tuple[dict, int]:
    """Load, check, write summary JSON and plots; returns (result, exit code)."""
    record = load_run(bag)
    result = check_run(record, vehicle, limits)
    result['bag'] = str(bag)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        if plots:
            result['plots'] = [str(p) for p in plot_run(record, vehicle, out_dir, limits)]
        (out_dir / 'check.json').write_text(json.dumps(result, indent=2, default=_json_default))
    return result, 0 if result['passed'] else 1


def _json_default(value):
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    raise TypeError(f'not JSON serialisable: {type(value).__name__}')


def vehicle_from_config(config_file: Path) -> VehicleParams:
    """Return the vehicle block (`/**: ros__parameters: vehicle.*`) of a parameter file."""
    from nmpcb_common.config import config_params
    return config_params(config_file, VehicleParams, '/**', 'vehicle.')


def summary_lines(result: dict) -> Sequence[str]:
    keys = ['passed', 'goal_reached', 'closest_to_goal_m', 'final_distance_to_goal_m', 'collision', 'min_clearance_m',
            'struck_while_stopped', 'moving_min_clearance_m', 'obstacles_source', 'control_rate_hz',
            'max_command_gap_s', 'missed_cycles',
            'driver_watchdog_stops', 'solve_ms',
            'scan_to_command_ms', 'speed_response',
            'fallbacks', 'limit_violations', 'sim_outcome']
    lines = [f'{k}: {result[k]}' for k in keys if k in result]
    lines += [f'FAIL: {f}' for f in result.get('failures', [])]
    lines += [f'bag problem: {p}' for p in result.get('problems', [])]
    return lines
