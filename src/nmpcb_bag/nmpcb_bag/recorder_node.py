"""mcap_recorder: records topics of the running graph into an MCAP bag folder.

It records as `ros2 bag record -s mcap` would (see bag/writer.py for the layout).

Subscribes raw (the CDR bytes go to disk undecoded) to the `topics` listed, or to every
discovered topic that has a publisher, looking again every `discovery_period` for new ones.
The recording subscriptions belong to a hidden intake node that no executor spins: every
`drain_period` a timer takes what each of them holds, with each message's receive and send
times, and writes the batch in the order received. A callback per message would cost an
executor wake-up per message, which was nearly all of the recorder's CPU.
Each subscription's QoS is adapted to the publishers it finds, as rosbag2 does: best-effort if
any publisher is, transient-local only if all are. The chunk in progress is closed and
metadata.yaml rewritten every `flush_period`, so a killed recorder loses at most that much.
A write error (disk full, ...) stops recording: it is logged, reported on `diagnostics` with
level ERROR, the subscriptions are dropped and the bag stays readable up to the last flush.
"""
from __future__ import annotations

import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, List, Optional, Set

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidTopicNameException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.validate_topic_name import validate_topic_name

from nmpcb_bag.definitions import DefinitionNotFound, message_definition
from nmpcb_bag.qos import INFINITE_NS, RecordedQos
from nmpcb_bag.reader import UnknownMessageType, message_class
from nmpcb_bag.writer import BagWriteError, BagWriter, TopicSpec, WriterOptions
from nmpcb_common.node import Diagnostics, Intake, declare_parameters, spin_node
from nmpcb_common.params import param


@dataclass
class RecorderParams:
    # Lists are space/comma-separated strings: rclpy cannot declare an empty string array.
    output: str = param('', '', 'bag folder to create; empty = rosbag2_YYYY_MM_DD-HH_MM_SS here')
    topics: str = param('', '', 'topics to record, separated by spaces or commas; empty = all')
    exclude: str = param('', '', 'regular expression; matching topic names are not recorded')
    include_hidden: bool = param(False, '', 'also record hidden topics (a name part starting with _)')
    compression: str = param('none', '', 'chunk compression: none, zstd or lz4')
    chunk_size: int = param(1024 * 1024, 'B', 'size of a chunk before it is written out')
    max_bag_size: int = param(0, 'B', 'split into a new .mcap after this much data; 0 = never')
    max_bag_duration: float = param(300.0, 's', 'split after this much message time; 0 = never (the MCAP '
                                    'writer holds an index record per flushed chunk until its file ends)')
    flush_period: float = param(0.5, 's', 'time between flushes (the most a crash can lose)')
    fsync: bool = param(False, '', 'fsync on every flush too (survives power loss; costs disk I/O)')
    discovery_period: float = param(1.0, 's', 'time between looks for new topics and publishers')
    subscription_depth: int = param(100, '', 'history depth of each recording subscription (it must hold a '
                                    "drain period's messages)")
    drain_period: float = param(0.1, 's', 'time between takes of what the subscriptions hold')


PARAMETERS = (('', RecorderParams),)


def split_list(text: str) -> List[str]:
    return [item for item in re.split(r'[\s,]+', text.strip()) if item]


def final_word(node: Node, text: str) -> None:
    """Log a node's last line.

    After Ctrl-C the context is already shut down and the ROS logger cannot reach /rosout (it
    prints a complaint instead): then the console it is.
    """
    if node.context.ok():
        node.get_logger().info(text)
    else:
        print(f'[{node.get_name()}] {text}', file=sys.stderr)


def default_bag_name() -> str:
    return time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S')


def is_hidden(topic: str) -> bool:
    return any(part.startswith('_') for part in topic.split('/'))


def recorded_qos(profile: QoSProfile) -> RecordedQos:
    """Return a publisher's offered QoS as the graph reports it.

    History UNKNOWN, depth 0: kept as reported, not invented.
    """
    def ns(duration) -> int:
        value = duration.nanoseconds
        return INFINITE_NS if value >= INFINITE_NS else value
    return RecordedQos(
        history=profile.history.short_key, depth=profile.depth,
        reliability=profile.reliability.short_key, durability=profile.durability.short_key,
        deadline_ns=ns(profile.deadline), lifespan_ns=ns(profile.lifespan),
        liveliness=profile.liveliness.short_key,
        liveliness_lease_duration_ns=ns(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions)


def request_qos(offered: List[RecordedQos], depth: int) -> QoSProfile:
    """Return a subscription QoS that matches every publisher (rosbag2's adapt_request_to_offers)."""
    reliable = all(q.reliability == 'reliable' for q in offered)
    latched = bool(offered) and all(q.durability == 'transient_local' for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


@dataclass
class _Recording:
    type_name: str
    msg_class: type
    qos: QoSProfile
    subscription: object
    publishers: int             # how many the topic had when last looked at


class RecorderNode(Node):
    def __init__(self, writer_factory: Callable[..., BagWriter] = BagWriter, **node_kwargs):
        super().__init__('mcap_recorder', **node_kwargs)
        self.params, = declare_parameters(self, PARAMETERS)
        p = self.params
        self.diagnostics = Diagnostics(self)
        self._topics = {self._resolve(t) for t in split_list(p.topics)}
        self._exclude = re.compile(p.exclude) if p.exclude else None
        options = WriterOptions(compression=p.compression, chunk_size=p.chunk_size,
                                max_bag_size=p.max_bag_size,
                                max_bag_duration_s=p.max_bag_duration, fsync=p.fsync)
        self.writer = writer_factory(Path(p.output or default_bag_name()), options)
        self.failure: Optional[str] = None
        self._recordings: Dict[str, _Recording] = {}
        self._ignored: Set[str] = set()
        self.diagnostics.set('bag', str(self.writer.folder))
        which = ' '.join(sorted(self._topics)) if self._topics else 'all topics'
        self.get_logger().info(f'recording to {self.writer.folder} ({which})')
        # Wall-clock timers: with use_sim_time the node clock stands still until /clock
        # arrives, and flushing must not wait for it.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._intake = Intake(self)
        self.create_timer(p.drain_period, self.drain, clock=steady)
        self.create_timer(p.discovery_period, self.discover, clock=steady)
        self.create_timer(p.flush_period, self.flush, clock=steady)
        self.discover()

    def _resolve(self, topic: str) -> str:
        try:
            validate_topic_name(topic)
        except InvalidTopicNameException as err:
            raise ValueError(f'{str(err).splitlines()[0]} {topic!r}') from None
        return self.resolve_topic_name(topic)

    # -- discovery --------------------------------------------------------------------------
    def _wanted(self, topic: str) -> bool:
        if self._topics:
            listed = topic in self._topics
        else:
            listed = self.params.include_hidden or not is_hidden(topic)
        return listed and not (self._exclude and self._exclude.search(topic))

    def discover(self) -> None:
        if self.failure:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self._ignored or not self._wanted(topic):
                continue
            recording = self._recordings.get(topic)
            # Only a publisher that joined can need a new subscription: the QoS of each is looked
            # at when their number changed (a look at all of them, every second, was a tenth of
            # the recorder's time).
            if recording is not None and self.count_publishers(topic) == recording.publishers:
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            offered = [recorded_qos(info.qos_profile) for info in publishers]
            if recording is not None:
                recording.publishers = len(publishers)
                self._adapt(topic, offered)
                continue
            try:
                self._start(topic, types, offered, str(publishers[0].topic_type_hash))
            except BagWriteError as err:
                self._fail(err)
                return
        self.diagnostics.set('topics', len(self._recordings))

    def _ignore(self, topic: str, why: str) -> None:
        self._ignored.add(topic)
        self.diagnostics.count('topics_not_recorded')
        self.get_logger().warning(f'not recording {topic}: {why}')

    def _start(self, topic: str, types: List[str], offered: List[RecordedQos],
               type_hash: str) -> None:
        if len(types) != 1:
            self._ignore(topic, f'published with several types ({", ".join(types)})')
            return
        type_name = types[0]
        try:
            msg_class = message_class(type_name)
        except UnknownMessageType as err:
            self._ignore(topic, str(err))
            return
        try:
            definition, encoding = message_definition(type_name), 'ros2msg'
        except (DefinitionNotFound, ValueError) as err:
            # rosbag2 records such topics with an empty schema too; readers then need the type.
            self.get_logger().warning(f'{topic}: no interface file for {err}; recording '
                                      f'without a message definition')
            definition, encoding = '', ''
        self.writer.add_topic(TopicSpec(topic, type_name, definition, tuple(offered), type_hash,
                                        definition_encoding=encoding))
        self._subscribe(topic, type_name, msg_class, request_qos(offered, self.params.subscription_depth),
                        len(offered))
        self.get_logger().info(f'recording {topic} ({type_name})')

    def _subscribe(self, topic: str, type_name: str, msg_class: type, qos: QoSProfile, publishers: int) -> None:
        subscription = self._intake.subscribe(msg_class, topic, qos)
        self._recordings[topic] = _Recording(type_name, msg_class, qos, subscription, publishers)

    def _adapt(self, topic: str, offered: List[RecordedQos]) -> None:
        """Subscribe again, relaxed, when a publisher that joined later may not match.

        It may not match the subscription we have: a best-effort offer to a reliable request,
        volatile to transient-local.
        """
        recording = self._recordings[topic]
        wanted = request_qos(offered, self.params.subscription_depth)
        relaxed = (wanted.reliability == ReliabilityPolicy.BEST_EFFORT
                   and recording.qos.reliability == ReliabilityPolicy.RELIABLE) or \
                  (wanted.durability == DurabilityPolicy.VOLATILE
                   and recording.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL)
        if not relaxed:
            return
        self._intake.unsubscribe(recording.subscription)
        self._subscribe(topic, recording.type_name, recording.msg_class, wanted, len(offered))
        self.diagnostics.count('resubscriptions')
        self.get_logger().warning(f'{topic}: a new publisher offers weaker QoS; subscribed again '
                                  f'as {wanted.reliability.short_key}/'
                                  f'{wanted.durability.short_key}')

    # -- writing ----------------------------------------------------------------------------
    def drain(self) -> None:
        """Write what every subscription holds, in the order it was received."""
        if self.failure:
            return
        batch = []
        for topic, recording in self._recordings.items():
            for data, info in Intake.take(recording.subscription):
                batch.append((info['received_timestamp'], info['source_timestamp'], topic, data))
        if not batch:
            return
        batch.sort(key=lambda message: message[0])
        # The middleware's stamps are on the system clock; the bag's times on the node's (sim
        # time when use_sim_time is set), as rosbag2 records them, and as the messages' headers.
        offset = self.get_clock().now().nanoseconds - time.time_ns()
        try:
            for received, sent, topic, data in batch:
                self.writer.write(topic, data, received + offset, (sent or received) + offset)
        except BagWriteError as err:
            self._fail(err)
            return
        self.diagnostics.count('messages_recorded', len(batch))

    def flush(self) -> None:
        if self.failure:
            return
        try:
            self.writer.flush()
        except BagWriteError as err:
            self._fail(err)
            return
        self.diagnostics.set('file', self.writer.current_file.name)

    def _fail(self, err: BagWriteError) -> None:
        self.failure = f'recording stopped: {err}'
        self.get_logger().error(f'{self.failure}; the bag is readable up to the last flush')
        for recording in self._recordings.values():
            self._intake.unsubscribe(recording.subscription)
        self._recordings.clear()
        self.writer.abandon()
        self.diagnostics.status(DiagnosticStatus.ERROR, self.failure)
        self.diagnostics.publish()

    def finish(self) -> None:
        """Record what the subscriptions still hold and close the bag (before the node is destroyed)."""
        self.drain()
        if self.failure is None:
            try:
                self.writer.close()
                final_word(self, f'bag written: {self.writer.folder} '
                           f'({self.writer.message_count} messages)')
            except BagWriteError as err:
                final_word(self, f'closing the bag failed: {err}; it is readable up to '
                           f'the last flush')

    def destroy_node(self) -> None:
        self._intake.destroy()
        super().destroy_node()


def record(node_kwargs: Optional[dict] = None) -> int:
    """Record in this process until Ctrl-C (0) or a write error (1); 2 = bad arguments."""
    rclpy.init()
    node = None
    try:
        node = RecorderNode(**(node_kwargs or {}))
        while rclpy.ok() and node.failure is None:
            rclpy.spin_once(node, timeout_sec=0.2)
    except (FileExistsError, ValueError, re.error, BagWriteError) as err:
        print(f'nmpcb record: {err}', file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.finish()
            node.destroy_node()
        rclpy.try_shutdown()
    return 1 if node is not None and node.failure else 0


def record_arguments(output: str = '', topics: Optional[List[str]] = None, exclude: str = '',
                     compression: str = 'none', max_bag_size: int = 0,
                     max_bag_duration: Optional[float] = None) -> dict:
    """Node keyword arguments for an in-process recorder (the `nmpcb record` command); None: the default."""
    duration = RecorderParams.max_bag_duration if max_bag_duration is None else max_bag_duration
    values = {'output': str(output), 'topics': ' '.join(topics or []), 'exclude': exclude,
              'compression': compression, 'max_bag_size': int(max_bag_size),
              'max_bag_duration': float(duration)}
    return {'parameter_overrides': [Parameter(k, value=v) for k, v in values.items()]}


def main(args=None) -> int:
    try:
        spin_node(RecorderNode, args)
    except (FileExistsError, ValueError, re.error, BagWriteError) as err:
        # A bad output folder or parameter is the user's to fix: say so, no traceback.
        print(f'mcap_recorder: {err}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
