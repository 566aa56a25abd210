"""The mcap_recorder node against a live graph.

A real recorder process stopped with SIGINT or killed with SIGKILL, and an in-process recorder
whose disk fills up.
"""
from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import rclpy
from bag_testkit import PYTHON, FullDisk, fields, sample_messages, subprocess_env
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import LaserScan

from nmpcb_bag.reader import Bag, read_messages
from nmpcb_bag.recorder_node import RecorderNode
from nmpcb_bag.writer import BagWriter
from nmpcb_bringup.launcher import crashed
from nmpcb_common.node import RELIABLE_QOS, SENSOR_QOS
from nmpcb_evaluation.testing import Graph

CONFIG = Path(__file__).resolve().parents[2] / 'config'


def wait_until(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.05)


def rosbags_counts(path: Path) -> dict:
    from rosbags.highlevel import AnyReader
    counts = {}
    with AnyReader([path]) as reader:
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    return counts


def test_records_live_topics_until_sigint(tmp_path):
    out = tmp_path / 'live'
    messages = sample_messages(count=15)
    with Graph(config=None) as graph:
        publishers = {'/scan': graph.publisher('scan', LaserScan, SENSOR_QOS),
                      '/odom': graph.publisher('odom', Odometry, RELIABLE_QOS)}
        graph.start('mcap_recorder', 'nmpcb_bag.recorder_node', params={
            'output': str(out), 'exclude': 'rosout|parameter_events|diagnostics',
            'discovery_period': 0.2})
        wait_until(lambda: all(p.get_subscription_count() for p in publishers.values()), 20,
                   'the recorder to subscribe')
        # A topic that appears only once recording runs is found by the periodic discovery.
        publishers['/cmd_vel'] = graph.publisher('cmd_vel', TwistStamped, RELIABLE_QOS)
        wait_until(lambda: publishers['/cmd_vel'].get_subscription_count(), 10,
                   'the recorder to find cmd_vel')
        for topic, msg, _ in messages:
            publishers[topic].publish(msg)
            time.sleep(0.005)
        time.sleep(0.5)
        codes = graph.stop()
    assert not crashed(codes), codes

    recorded = {}
    for topic, _, _, msg in read_messages(out):
        recorded.setdefault(topic, []).append(fields(msg))
    published = {}
    for topic, msg, _ in messages:
        published.setdefault(topic, []).append(fields(msg))
    assert recorded == published
    assert rosbags_counts(out) == rosbags_counts(out / 'live_0.mcap') == {
        t: len(v) for t, v in published.items()}

    bag = Bag(out)
    assert bag.problems == []
    assert bag.topics['/scan'].offered_qos[0].reliability == 'best_effort'
    assert bag.topics['/odom'].offered_qos[0].reliability == 'reliable'
    assert bag.topics['/odom'].offered_qos[0].history == 'unknown'   # as the graph reports it
    assert bag.topics['/scan'].type_hash == (
        'RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828')
    assert set(bag.topics) == {'/scan', '/odom', '/cmd_vel'}


def test_sigkill_loses_at_most_the_last_second(tmp_path):
    out = tmp_path / 'killed'
    sent = []   # (monotonic time, stamp sec)
    with Graph(config=None) as graph:
        odom = graph.publisher('odom', Odometry, RELIABLE_QOS)
        # The shipped parameter file goes through rcl's YAML parser; -p overrides win.
        graph.start('mcap_recorder', 'nmpcb_bag.recorder_node', params={
            'output': str(out), 'topics': 'odom', 'discovery_period': 0.2},
            params_file=CONFIG / 'sim_paper.yaml')
        wait_until(lambda: odom.get_subscription_count(), 20, 'the recorder to subscribe')
        for i in range(45):
            msg = Odometry()
            msg.header.stamp.sec = i
            odom.publish(msg)
            sent.append((time.monotonic(), i))
            time.sleep(0.05)
        killed_at = time.monotonic()
        graph.kill('mcap_recorder', signal.SIGKILL)
        graph.stop()

    bag = Bag(out)
    assert any('no footer' in p for p in bag.problems)
    stamps = [msg.header.stamp.sec for _, _, _, msg in bag.decoded()]
    must_have = [i for t, i in sent if t < killed_at - 1.0]
    assert must_have and set(must_have) <= set(stamps), (must_have, stamps)
    assert stamps == sorted(stamps)
    info = (out / 'metadata.yaml').read_text()
    assert 'killed_0.mcap' in info and '/odom' in info


def test_a_best_effort_publisher_joining_later_is_recorded_too(tmp_path):
    out = tmp_path / 'mixed'
    with Graph(config=None) as graph:
        reliable = graph.publisher('odom', Odometry, RELIABLE_QOS)
        graph.start('mcap_recorder', 'nmpcb_bag.recorder_node', params={
            'output': str(out), 'topics': 'odom', 'discovery_period': 0.2})
        wait_until(lambda: reliable.get_subscription_count(), 20, 'the recorder to subscribe')
        lossy = graph.node.create_publisher(Odometry, 'odom', SENSOR_QOS)
        # A reliable subscription never matches a best-effort publisher: the recorder must
        # subscribe again, best-effort.
        wait_until(lambda: lossy.get_subscription_count(), 20, 'the recorder to resubscribe')
        time.sleep(0.3)
        for i in range(5):
            msg = Odometry()
            msg.header.stamp.sec = i
            (reliable if i % 2 else lossy).publish(msg)
            time.sleep(0.05)
        time.sleep(0.5)
        graph.stop()
    stamps = [m.header.stamp.sec for _, _, _, m in read_messages(out)]
    assert stamps == [0, 1, 2, 3, 4]


def test_shipped_parameter_file_holds_every_parameter_with_its_default():
    import dataclasses

    import yaml

    from nmpcb_bag.recorder_node import RecorderParams
    shipped = yaml.safe_load((CONFIG / 'sim_paper.yaml').read_text())
    assert shipped['mcap_recorder']['ros__parameters'] == {
        f.name: f.default for f in dataclasses.fields(RecorderParams)}


def test_disk_full_stops_recording_and_reports_it(tmp_path, ros_domain):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    FullDisk.room = 100_000   # room for a few flushed chunks of scans before it fills
    diagnostics = []
    try:
        recorder = RecorderNode(
            writer_factory=lambda folder, options: BagWriter(folder, options, opener=FullDisk),
            context=context, parameter_overrides=[
                Parameter('output', value=str(tmp_path / 'full')),
                Parameter('topics', value='scan'), Parameter('flush_period', value=0.1),
                Parameter('discovery_period', value=0.2)])
        probe = rclpy.create_node('probe', context=context)
        scan = probe.create_publisher(LaserScan, 'scan', SENSOR_QOS)
        probe.create_subscription(DiagnosticArray, 'diagnostics', diagnostics.append,
                                  RELIABLE_QOS)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(recorder)
        executor.add_node(probe)
        deadline = time.monotonic() + 20
        messages = [m for _, m, _ in sample_messages(400) if isinstance(m, LaserScan)]
        while recorder.failure is None or not any(
                s.level == DiagnosticStatus.ERROR for d in diagnostics for s in d.status):
            assert time.monotonic() < deadline, 'the full disk was not reported'
            scan.publish(messages[len(diagnostics) % len(messages)])
            executor.spin_once(timeout_sec=0.01)
        assert 'disk full' in recorder.failure
        error = next(s for d in diagnostics for s in d.status if s.level == DiagnosticStatus.ERROR)
        assert 'disk full' in error.message and error.name.endswith('mcap_recorder')
        assert recorder.count_subscribers('scan') == 0 or not recorder._recordings
        executor.shutdown()
        recorder.destroy_node()   # must not hang or raise after the failure
        probe.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    bag = Bag(tmp_path / 'full')
    assert bag.topics['/scan'].message_count > 0


def test_bad_parameters_are_reported_without_a_traceback(tmp_path, ros_domain):
    result = subprocess.run(
        [PYTHON, '-m', 'nmpcb_bag.recorder_node', '--ros-args', '-p',
         f'output:={tmp_path / "never"}', '-p', 'compression:=gzip', '-p', 'topics:=scan 3d'],
        env=subprocess_env(ros_domain), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert 'mcap_recorder: ' in result.stderr and 'Traceback' not in result.stderr
    assert not (tmp_path / 'never').exists()


def test_cli_records_until_ctrl_c_and_refuses_an_existing_folder(tmp_path, ros_domain):
    env = subprocess_env(ros_domain)
    (tmp_path / 'taken').mkdir()
    (tmp_path / 'taken' / 'x').write_text('')
    refused = subprocess.run([PYTHON, '-m', 'nmpcb_bringup.cli', 'record', '-o',
                              str(tmp_path / 'taken')], env=env, capture_output=True, text=True,
                             timeout=60)
    assert refused.returncode == 2 and 'already exists' in refused.stderr
    assert 'Traceback' not in refused.stderr

    out = tmp_path / 'cli'
    with Graph(config=None) as graph:
        odom = graph.publisher('odom', Odometry, RELIABLE_QOS)
        proc = subprocess.Popen([PYTHON, '-m', 'nmpcb_bringup.cli', 'record', '-o', str(out),
                                 '--compression', 'zstd', 'odom'], env=subprocess_env(graph.domain_id),
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            wait_until(lambda: odom.get_subscription_count(), 20, 'nmpcb record to subscribe')
            for i in range(5):
                msg = Odometry()
                msg.pose.pose.position.x = float(i)
                odom.publish(msg)
            time.sleep(0.5)
        finally:
            proc.send_signal(signal.SIGINT)
            output, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, output
    xs = [m.pose.pose.position.x for _, _, _, m in read_messages(out)]
    assert xs == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert rosbags_counts(out) == {'/odom': 5}
