"""The process launcher under `nmpcb demo`: prefixed logs, clean stop, no orphans."""
import io
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from nmpcb_bringup.launcher import NodeSpec, ProcessGroup, crashed, ros_environment
from nmpcb_common.signals import PARENT_DEATH_SIGNAL
from nmpcb_evaluation.bench.stops import read_bag

MCAP_MAGIC = b'\x89MCAP0\r\n'


def test_environment_keeps_ros_on_loopback_and_off_the_default_domain(monkeypatch):
    monkeypatch.delenv('ROS_DOMAIN_ID', raising=False)
    monkeypatch.delenv('ROS_AUTOMATIC_DISCOVERY_RANGE', raising=False)
    env = ros_environment()
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert env['ROS_DOMAIN_ID'] not in ('', '0')
    monkeypatch.setenv('ROS_DOMAIN_ID', '17')
    assert ros_environment()['ROS_DOMAIN_ID'] == '17'


def test_logs_are_prefixed_and_all_children_stop_together(ros_domain):
    out = io.StringIO()
    with ProcessGroup(ros_environment(domain_id=ros_domain), output=out) as group:
        group.start(NodeSpec('ackermann_sim', 'nmpcb_sim.sim_node'))
        assert group.wait(lambda: 'scenario' in out.getvalue(), timeout=30)
        codes = group.stop()
    assert crashed(codes) == {}
    assert any(line.startswith('[ackermann_sim] ') for line in out.getvalue().splitlines())


def test_a_background_node_runs_at_a_lower_priority_than_the_rest(ros_domain):
    from nmpcb_bringup.graph import RECORDER, RECORDER_NICENESS, GraphChoice, build_graph
    from nmpcb_common.config import config_path
    specs = {s.name: s for s in build_graph(GraphChoice(config_path('sim_paper'), record_dir=Path('bag')), True)}
    assert specs[RECORDER].niceness == RECORDER_NICENESS > 0
    assert all(s.niceness == 0 for name, s in specs.items() if name != RECORDER)
    with ProcessGroup(ros_environment(domain_id=ros_domain), output=io.StringIO()) as group:
        plain = group.start(NodeSpec('ackermann_sim', 'nmpcb_sim.sim_node'))
        background = group.start(NodeSpec('dubins_planner', 'nmpcb_planner.dubins_node', niceness=RECORDER_NICENESS))
        assert os.getpriority(os.PRIO_PROCESS, background.pid) - os.getpriority(os.PRIO_PROCESS, plain.pid) \
            == RECORDER_NICENESS
        group.stop()


def test_a_dying_child_ends_the_wait(ros_domain):
    with ProcessGroup(ros_environment(domain_id=ros_domain), output=io.StringIO()) as group:
        group.start(NodeSpec('ackermann_sim', 'nmpcb_sim.sim_node', parameters={'scenario': '/no/such.yaml'}))
        assert not group.wait(lambda: False, timeout=30)
        assert group.dead()['ackermann_sim'] != 0
        assert crashed(group.stop()) != {}


def test_a_killed_launcher_leaves_no_orphans_and_its_recorder_closes_the_bag(tmp_path, ros_domain):
    pidfile, bag = tmp_path / 'child.pid', tmp_path / 'bag'
    script = textwrap.dedent(f'''
        import io, time
        from nmpcb_bringup.launcher import NodeSpec, ProcessGroup, ros_environment
        group = ProcessGroup(ros_environment(domain_id={ros_domain}), output=io.StringIO())
        proc = group.start(NodeSpec('mcap_recorder', 'nmpcb_bag.recorder_node', parameters={{'output': {str(bag)!r}}}))
        open({str(pidfile)!r}, 'w').write(str(proc.pid))
        time.sleep(60)
    ''')
    parent = subprocess.Popen([sys.executable, '-c', script])
    deadline = time.monotonic() + 30
    while not (pidfile.exists() and any(bag.glob('*.mcap'))) and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)     # a flush or two, and the recorder spinning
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
    assert read_bag(bag).startswith('ok'), read_bag(bag)
    assert next(bag.glob('*.mcap')).read_bytes().endswith(MCAP_MAGIC)


def test_the_parent_death_signal_again_and_again_still_lets_the_recorder_close_its_bag(tmp_path, ros_domain):
    # The kernel sends it again each time the orphan passes to another of the dying launcher's
    # threads; as SIGTERM, the second one exited at once and left the bag without its footer.
    bag = tmp_path / 'bag'
    with ProcessGroup(ros_environment(domain_id=ros_domain), output=io.StringIO()) as group:
        recorder = group.start(NodeSpec('mcap_recorder', 'nmpcb_bag.recorder_node', parameters={'output': str(bag)}))
        assert group.wait(lambda: any(bag.glob('*.mcap')), timeout=30) or pytest.fail('no bag')
        time.sleep(1.0)
        for _ in range(3):      # spaced so that they land during the stop, not merged into one
            os.kill(recorder.pid, PARENT_DEATH_SIGNAL)
            time.sleep(0.05)
        recorder.wait(10)
    assert next(bag.glob('*.mcap')).read_bytes().endswith(MCAP_MAGIC)
    assert read_bag(bag).startswith('ok'), read_bag(bag)


def test_a_stop_signal_while_the_graph_stops_is_kept_not_lost():
    # A bench's SIGTERM that lands while a finished run's graph stops ends the bench after it.
    with ProcessGroup(ros_environment(), output=io.StringIO()) as group, group.stopped_by_signals():
        assert not group.signalled
        group.stop()                        # a run that ended: its graph stops
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.2)                     # the handler runs: no KeyboardInterrupt now
        assert group.signalled
