"""`nmpcb check` on real recordings.

A drive into a wall fails, a clean drive to the goal passes, a user error is a message and exit
code 2, not a traceback.
"""
import subprocess
import sys
import time

import pytest
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from std_msgs.msg import String

from nmpcb_evaluation.testing import Graph

# The scripted driver here is a test loop, not a 10 Hz controller: the sim's watchdog and the
# check allow it longer gaps.
SCRIPT_WATCHDOG_S = 0.5

SCENARIO = """
name: wall_at_20
bounds: [-50, -50, 80, 50]
start: [0.0, 0.0, 0.0]
goal: [{goal_x}, 0.0, 0.0]
goal_tolerance: 1.0
obstacles:
  - {{type: polygon, vertices: [[20, -10], [22, -10], [22, 10], [20, 10]]}}
"""


def record_scripted_drive(tmp_path, goal_x: float, stop_at_x: float):
    """Drive straight at 3 m/s until odom passes stop_at_x (or the sim ends the run), recorded."""
    scenario = tmp_path / 'scenario.yaml'
    scenario.write_text(SCENARIO.format(goal_x=goal_x))
    bag = tmp_path / 'bag'
    with Graph() as graph:
        graph.start('mcap_recorder', 'nmpcb_bag.recorder_node', params={'output': str(bag)})
        graph.start('ackermann_sim', 'nmpcb_sim.sim_node',
                    params={'scenario': str(scenario), 'sim.command_timeout': SCRIPT_WATCHDOG_S})
        graph.wait_for('odom', Odometry, timeout=20)
        time.sleep(2.0)   # the recorder discovers the sim's topics
        pub = graph.publisher('cmd_vel', TwistStamped)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            msg = TwistStamped()
            msg.twist.linear.x = 3.0
            pub.publish(msg)
            odom = graph.messages('odom', Odometry)
            status = graph.messages('sim/status', String)
            if (odom and odom[-1].pose.pose.position.x >= stop_at_x) or (status and status[-1].data != 'running'):
                break
            graph.subscribe('sim/status', String)
            time.sleep(0.1)
        for _ in range(20):   # brake under command until stopped, so the bag ends at rest
            pub.publish(TwistStamped())
            time.sleep(0.1)
    return bag


def run_check(bag, out):
    return subprocess.run([sys.executable, '-m', 'nmpcb_bringup.cli', 'check', str(bag), '--out', str(out),
                           '--control-rate', '5', '--watchdog', str(SCRIPT_WATCHDOG_S)],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.slow
def test_check_fails_on_a_recorded_collision(tmp_path):
    bag = record_scripted_drive(tmp_path, goal_x=60.0, stop_at_x=40.0)
    result = run_check(bag, tmp_path / 'check')
    assert result.returncode == 1, result.stdout + result.stderr
    assert 'FAIL: collision' in result.stdout
    assert (tmp_path / 'check' / 'trajectory.png').is_file()


@pytest.mark.slow
def test_check_passes_a_clean_run_to_the_goal(tmp_path):
    bag = record_scripted_drive(tmp_path, goal_x=8.0, stop_at_x=7.5)
    result = run_check(bag, tmp_path / 'check')
    assert 'collision: False' in result.stdout, result.stdout + result.stderr
    assert 'goal_reached: True' in result.stdout, result.stdout
    assert result.returncode == 0, result.stdout + result.stderr


def test_a_missing_or_corrupt_bag_is_a_message_not_a_traceback(tmp_path):
    bad = tmp_path / 'broken.mcap'
    bad.write_bytes(b'not an mcap file at all')
    for path in (tmp_path / 'nothing_here', bad):
        result = run_check(path, tmp_path / 'out')
        assert result.returncode == 2, result.stdout + result.stderr
        assert 'Traceback' not in result.stderr and 'nmpcb check:' in result.stderr
