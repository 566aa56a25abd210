"""The process launcher under `nmpcb demo`: prefixed logs, clean stop, no orphans."""
import io
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from nmpcb_bringup.launcher import NodeSpec, ProcessGroup, crashed, ros_environment


def test_environment_keeps_ros_on_loopback_and_off_the_default_domain(monkeypatch):
    monkeypatch.delenv('ROS_DOMAIN_ID', raising=False)
    monkeypatch.delenv('ROS_AUTOMATIC_DISCOVERY_RANGE', raising=False)
    env = ros_environment()
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert env['ROS_DOMAIN_ID'] not in ('', '0')
    monkeypatch.setenv('ROS_DOMAIN_ID', '17')
    assert ros_environment()['ROS_DOMAIN_ID'] == '17'


def test_logs_are_prefixed_and_all_children_stop_together():
    out = io.StringIO()
    with ProcessGroup(ros_environment(domain_id=6), output=out) as group:
        group.start(NodeSpec('ackermann_sim', 'nmpcb_sim.sim_node'))
        assert group.wait(lambda: 'scenario' in out.getvalue(), timeout=30)
        codes = group.stop()
    assert crashed(codes) == {}
    assert any(line.startswith('[ackermann_sim] ') for line in out.getvalue().splitlines())


def test_a_background_node_runs_at_a_lower_priority_than_the_rest():
    from nmpcb_bringup.graph import RECORDER, RECORDER_NICENESS, GraphChoice, build_graph
    from nmpcb_common.config import config_path
    specs = {s.name: s for s in build_graph(GraphChoice(config_path('sim_paper'), record_dir=Path('bag')), True)}
    assert specs[RECORDER].niceness == RECORDER_NICENESS > 0
    assert all(s.niceness == 0 for name, s in specs.items() if name != RECORDER)
    with ProcessGroup(ros_environment(domain_id=6), output=io.StringIO()) as group:
        plain = group.start(NodeSpec('ackermann_sim', 'nmpcb_sim.sim_node'))
        background = group.start(NodeSpec('dubins_planner', 'nmpcb_planner.dubins_node', niceness=RECORDER_NICENESS))
        assert os.getpriority(os.PRIO_PROCESS, background.pid) - os.getpriority(os.PRIO_PROCESS, plain.pid) \
            == RECORDER_NICENESS
        group.stop()


def test_a_dying_child_ends_the_wait():
    with ProcessGroup(ros_environment(domain_id=6), output=io.StringIO()) as group:
        group.start(NodeSpec('ackermann_sim', 'nmpcb_sim.sim_node', parameters={'scenario': '/no/such.yaml'}))
        assert not group.wait(lambda: False, timeout=30)
        assert group.dead()['ackermann_sim'] != 0
        assert crashed(group.stop()) != {}


def test_a_killed_launcher_leaves_no_orphans(tmp_path):
    pidfile = tmp_path / 'child.pid'
    script = textwrap.dedent(f'''
        import io, time
        from nmpcb_bringup.launcher import NodeSpec, ProcessGroup, ros_environment
        group = ProcessGroup(ros_environment(domain_id=6), output=io.StringIO())
        proc = group.start(NodeSpec('ackermann_sim', 'nmpcb_sim.sim_node'))
        open({str(pidfile)!r}, 'w').write(str(proc.pid))
        time.sleep(60)
    ''')
    parent = subprocess.Popen([sys.executable, '-c', script])
    deadline = time.monotonic() + 30
    while not pidfile.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    child = int(pidfile.read_text())
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.kill(child, signal.SIGKILL)
        raise AssertionError('the child outlived its killed launcher')
