"""The README's main command end to end, and the graph surviving a dead controller."""
import json
import signal
import subprocess
import sys
import time

import pytest
from nav_msgs.msg import Odometry

from nmpcb_bringup.demo import GRAPH_SETTLE_S
from nmpcb_bringup.launcher import ros_environment
from nmpcb_common.msgconv import stamp_to_seconds
from nmpcb_evaluation.testing import Graph

CAR_MAX_ACCEL = 2.0   # sim_paper.yaml vehicle.max_accel
WATCHDOG_S = 0.2      # sim.command_timeout
RECORDER_DISCOVERY_PERIOD_S = 1.0   # mcap_recorder.discovery_period


@pytest.mark.slow
def test_demo_drives_the_default_scenario_to_the_goal_and_checks_its_bag(tmp_path, ros_domain):
    out = tmp_path / 'run'
    proc = subprocess.run([sys.executable, '-m', 'nmpcb_bringup.cli', 'demo', '--out', str(out)],
                          env=ros_environment(domain_id=ros_domain), capture_output=True, text=True, timeout=400)
    summary = json.loads((out / 'summary.json').read_text())
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert summary['outcome'] == 'goal_reached'
    assert summary['crashed'] == {}
    assert set(summary['nodes']) >= {'ackermann_sim', 'scan_to_polygons', 'neural_dubins_planner',
                                     'mpc_controller', 'mcap_recorder'}
    assert summary['check']['passed'], summary['check']['failures']
    # The kind car follows cmd_vel at once, and its odometry is the truth (nmpcb check identifies it).
    response = summary['check']['speed_response']
    assert response['dead_time_s'] <= 0.02 and response['time_constant_s'] <= 0.02
    assert response['odometry_scale'] == pytest.approx(1.0, abs=0.005)
    assert (out / 'trajectory.png').is_file() and (out / 'computation_time.png').is_file()
    assert (out / 'bag' / 'metadata.yaml').is_file()
    assert all(mb and mb > 10 for mb in summary['peak_rss_mb'].values())
    assert summary['controller_active_after_s'] >= GRAPH_SETTLE_S
    # The planner after the controller: its watch for progress starts once the car can move.
    active = summary['active_after_s']
    assert active['mpc_controller'] <= active['neural_dubins_planner'] < active['mpc_controller'] + 5.0
    assert first_moving_command_after_activation(out / 'bag')


def first_moving_command_after_activation(bag) -> bool:
    """Whether the controller told the car to move only once the launcher had activated it."""
    from rosbags.highlevel import AnyReader
    active_at, moving = None, []
    with AnyReader([bag]) as reader:
        wanted = [c for c in reader.connections if c.topic in ('/cmd_vel', '/mpc_controller/transition_event')]
        for connection, _, raw in reader.messages(wanted):
            msg = reader.deserialize(raw, connection.msgtype)
            if connection.topic == '/cmd_vel':
                if msg.twist.linear.x != 0.0:
                    moving.append(stamp_to_seconds(msg.header.stamp))
            elif msg.goal_state.label == 'active':
                active_at = msg.timestamp * 1e-9
    return active_at is not None and bool(moving) and min(moving) > active_at


@pytest.mark.slow
def test_a_killed_controller_stops_the_car_and_the_bag_still_reads(tmp_path):
    from rosbags.highlevel import AnyReader
    bag = tmp_path / 'bag'
    with Graph() as graph:
        graph.start('mcap_recorder', 'nmpcb_bag.recorder_node', params={'output': str(bag)})
        graph.start('ackermann_sim', 'nmpcb_sim.sim_node', params={'publish_ground_truth_obstacles': True})
        graph.start('dubins_planner', 'nmpcb_planner.dubins_node')
        graph.start('mpc_controller', 'nmpcb_controller.controller_node')
        graph.wait_for('odom', Odometry, lambda m: m.twist.twist.linear.x > 1.5, timeout=90)
        # Two of the recorder's looks for new topics (discovery_period) while the car drives: it
        # records cmd_vel from the look after the controller's publisher became known to it.
        time.sleep(2 * RECORDER_DISCOVERY_PERIOD_S)
        graph.kill('mpc_controller', signal.SIGKILL)
        killed = time.time()                 # the clock the sim stamps odometry with
        graph.group.processes.pop('mpc_controller').wait(5)   # killed on purpose: not a crash
        graph.wait_for('odom', Odometry, lambda m: m.twist.twist.linear.x == 0.0, timeout=6)
        # Judged by the odometry's stamps, not by when the probe received it.
        after = [(stamp_to_seconds(m.header.stamp) - killed, m.twist.twist.linear.x)
                 for m in graph.messages('odom', Odometry) if stamp_to_seconds(m.header.stamp) >= killed]
        peak_at, peak = max(after, key=lambda sample: sample[1])
        assert peak_at < WATCHDOG_S + 0.1          # the watchdog trips, then the car only slows
        stopped_at = next(at for at, speed in after if speed == 0.0)
        assert stopped_at < WATCHDOG_S + peak / CAR_MAX_ACCEL + 0.2
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts['/odom'] > 100 and counts['/cmd_vel'] > 10
        assert sum(1 for _ in reader.messages([c for c in reader.connections if c.topic == '/odom'])) == counts['/odom']
