"""spin_node's shutdown: the node's own last work runs, and a hung rclpy teardown is bounded."""
import signal
import subprocess
import sys
import time

from nmpcb_bringup.launcher import ros_environment

NODE = """
import time
from rclpy.node import Node
from nmpcb_common.node import spin_node

class Hanging(Node):
    def __init__(self):
        super().__init__('hanging_teardown')
        self.create_timer(0.05, lambda: print('spinning', flush=True))

    def finish(self):
        print('finished', flush=True)

    def destroy_node(self):
        time.sleep(60)               # as rclpy's destroy_when_not_in_use, now and then

spin_node(Hanging)
"""


def test_a_hung_teardown_ends_the_process_after_the_nodes_own_last_work(tmp_path, ros_domain):
    proc = subprocess.Popen([sys.executable, '-c', NODE], env=ros_environment(domain_id=ros_domain),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == 'spinning'
    signalled = time.monotonic()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=10)
    took = time.monotonic() - signalled
    assert proc.returncode == 0, err
    assert 'finished' in out
    assert 'rclpy did not shut down' in err
    assert took < 4.0                 # the teardown's deadline, not the node's 60 s


def test_a_hung_last_work_of_the_node_exits_hard_saying_where(ros_domain):
    hung_finish = NODE.replace("print('finished', flush=True)", 'time.sleep(60)').replace(
        'time.sleep(60)               # as rclpy', 'pass  # as rclpy')
    proc = subprocess.Popen([sys.executable, '-c', hung_finish], env=ros_environment(domain_id=ros_domain),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == 'spinning'
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 1, err
    assert 'Timeout' in err and 'in finish' in err, err
