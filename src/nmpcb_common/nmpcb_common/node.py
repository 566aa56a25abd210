"""What every nmpcb node shares.

Parameters declared from dataclasses, the QoS of the topic contract, diagnostics with
counters, and the body of a clean `main()`.

Node modules import this; the pure cores never do.
"""
from __future__ import annotations

import dataclasses
import faulthandler
import gc
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Dict, Sequence, Tuple, Type, TypeVar

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions

from nmpcb_common.cdr import MalformedMessage
from nmpcb_common.params import field_default, field_info
from nmpcb_common.signals import PARENT_DEATH_SIGNAL, STOP_SIGNALS

try:  # rclpy's C++ events executor (Jazzy 7.1 and later): a small fraction of the Python work
    # per callback of the wait-set executor, which rebuilds its wait set on every wake-up.
    from rclpy.experimental import EventsExecutor as NodeExecutor
except ImportError:
    NodeExecutor = SingleThreadedExecutor

T = TypeVar('T')
_STOP_POLL_S = 0.1
# A node's own last work at shutdown ends within this, or the process exits hard (1) [s].
SHUTDOWN_DEADLINE_S = 3.0
# rclpy's part of the shutdown, after the node's own last work; past it the process exits 0 [s].
TEARDOWN_DEADLINE_S = 2.0
# spin_once calls that run what the executor still has queued at shutdown (each runs at most
# one callback of the node; an empty queue returns at once).
_DRAIN_SPINS = 50
# How often a node looks whether its parent is still there [s].
PARENT_POLL_S = 0.5

SENSOR_QOS = qos_profile_sensor_data
RELIABLE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST)
LATEST_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _ros_value(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    return value


# A node's parameter sets: (prefix, parameter dataclass) pairs, in the order they are declared.
Parameters = Sequence[Tuple[str, type]]


def declare_dataclass(node: Node, cls: Type[T], prefix: str = '') -> T:
    """Declare one ROS parameter per dataclass field and return the filled dataclass.

    Each parameter is `prefix` + the field name, with the default and description of the
    field's param(...); the values are the ones the node was given.
    """
    values = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        default = field_default(f)
        name = prefix + f.name
        if dataclasses.is_dataclass(default):
            values[f.name] = declare_dataclass(node, type(default), name + '.')
            continue
        info = field_info(cls, f, name)
        value = node.declare_parameter(name, _ros_value(default),
                                       ParameterDescriptor(description=info.description)).value
        if isinstance(default, float) and isinstance(value, int):
            value = float(value)
        if isinstance(default, tuple):
            value = tuple(value)
        values[f.name] = value
    return cls(**values)


def declare_parameters(node: Node, parameters: Parameters) -> list:
    """Declare every parameter set of a node and return the filled dataclasses in order.

    The sets are its module's PARAMETERS; parameters it was given but does not have are warned
    about.
    """
    values = [declare_dataclass(node, cls, prefix) for prefix, cls in parameters]
    report_unknown_parameters(node)
    return values


SHARED_PREFIXES = ('vehicle.',)


def report_unknown_parameters(node: Node) -> list:
    """Warn about parameters the node was given but never declared (typos in the YAML).

    The graph-wide `/**` block (vehicle.*) reaches every node; a node that models no car
    ignores it, a node that does reports typos in it too.
    """
    declared = set(node._parameters)
    given = set(getattr(node, '_parameter_overrides', {}))

    def shared_and_unused(name: str) -> bool:
        return any(name.startswith(prefix) and not any(d.startswith(prefix) for d in declared)
                   for prefix in SHARED_PREFIXES)
    unknown = sorted(p for p in given - declared if p != 'use_sim_time' and not shared_and_unused(p))
    for name in unknown:
        node.get_logger().warning(f'unknown parameter {name!r} given to {node.get_name()}; ignored')
    return unknown


class Diagnostics:
    """A node's counters and gauges, published as one DiagnosticStatus on `diagnostics`."""

    def __init__(self, node: Node, period: float = 1.0):
        self._node = node
        self._pub = node.create_publisher(DiagnosticArray, 'diagnostics', RELIABLE_QOS)
        self.counters: Dict[str, int] = {}
        self.values: Dict[str, Any] = {}
        self.level = DiagnosticStatus.OK
        self.message = 'ok'
        node.create_timer(period, self.publish)

    def count(self, key: str, n: int = 1) -> None:
        self.counters[key] = self.counters.get(key, 0) + n

    def set(self, key: str, value: Any) -> None:
        self.values[key] = value

    def status(self, level: int, message: str) -> None:
        self.level, self.message = level, message

    def decoded(self, decode: Callable[[bytes], Any], data: bytes, counter: str, topic: str) -> Any:
        """Return decode(data) of a message taken as bytes; None when they are not that message.

        Then `counter` is counted and the reason logged (at most every 5 s): damaged bytes
        change nothing.
        """
        try:
            return decode(data)
        except MalformedMessage as err:
            self.count(counter)
            self._node.get_logger().error(f'{topic}: {err}; ignored', throttle_duration_sec=5.0)
            return None

    def publish(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        status = DiagnosticStatus(level=self.level,
                                  name=self._node.get_fully_qualified_name(), message=self.message,
                                  hardware_id=self._node.get_name())
        items = {**self.values, **self.counters}
        status.values = [KeyValue(key=k, value=_format(v)) for k, v in items.items()]
        msg.status = [status]
        self._pub.publish(msg)


class Intake:
    """Subscriptions that no executor spins: `take` returns what one holds when the node needs it.

    A callback per message costs an executor wake-up per message: a 50 Hz topic read by a
    10 Hz step, or recorded, costs its reader several times what taking the messages in one go
    does. The subscriptions belong to a hidden node, `_<node>_intake`, of the node's context
    (the same DDS participant). It takes none of the process's arguments: topics are resolved by
    the node, with its remappings, once.
    """

    def __init__(self, node: Node):
        self._owner = node
        self.node = rclpy.create_node(f'_{node.get_name()}_intake', namespace=node.get_namespace(),
                                      context=node.context, use_global_arguments=False,
                                      start_parameter_services=False, enable_rosout=False)

    def subscribe(self, msg_type: type, topic: str, qos: QoSProfile):
        # No executor spins the intake node, so the callback is never called: take() takes.
        return self.node.create_subscription(msg_type, self._owner.resolve_topic_name(topic), lambda _: None, qos,
                                             raw=True)

    def unsubscribe(self, subscription) -> None:
        self.node.destroy_subscription(subscription)

    @staticmethod
    def take(subscription) -> list:
        """Return (serialized message, message info) of each message the subscription holds, oldest first.

        The info's `received_timestamp` and `source_timestamp` are ns on the system clock.
        """
        taken = []
        with subscription.handle:
            while (message := subscription.handle.take_message(subscription.msg_type, True)) is not None:
                taken.append(message)
        return taken

    def destroy(self) -> None:
        self.node.destroy_node()


def _format(value: Any) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


def spin_node(factory: Callable[[], Node], args=None) -> None:
    """Run the body of every node's main(): init, spin, and a shutdown that always ends.

    SIGINT, SIGTERM and SIGHUP set a flag that the spin loop checks between callbacks (rclpy's
    own handlers would shut the context down under a running callback, which then fails in
    take/publish like a crash); a second signal exits at once. PARENT_DEATH_SIGNAL, however often
    it comes, only begins the stop. The shutdown takes the node out
    of its executor, runs the node's own last work (`finish`), then tears rclpy down. Both parts
    are bounded: past SHUTDOWN_DEADLINE_S in the node's work the process exits hard (1), printing
    where it hung; past TEARDOWN_DEADLINE_S in rclpy's teardown it exits 0, the work being done.
    A node whose parent (the launcher) is gone stops by itself, whatever became of the
    parent-death signal.
    """
    # A crash (a segfault in a C extension) prints every thread's Python stack to stderr,
    # which the launcher keeps in the node's log.
    faulthandler.enable()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    signalled = threading.Event()

    def on_signal(signum, frame) -> None:
        if signalled.is_set():
            os._exit(128 + signum)
        signalled.set()
        _begin_stop(stop)
    for sig in STOP_SIGNALS:
        signal.signal(sig, on_signal)
    signal.signal(PARENT_DEATH_SIGNAL, lambda signum, frame: _begin_stop(stop))
    threading.Thread(target=_stop_without_parent, args=(stop, os.getppid()), daemon=True).start()
    node = executor = None
    try:
        node = factory()
        # What the node built at start-up (network, solver, messages' classes) lives as long as
        # the process: frozen, the collector stops walking it. A full collection otherwise takes
        # ~95 ms in the planner (180,000 objects with torch), a stall in the control chain.
        gc.collect()
        gc.freeze()
        executor = NodeExecutor()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=_STOP_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # A C-level watchdog (it needs no GIL): if the node's own last work hangs, the process ends.
        faulthandler.dump_traceback_later(SHUTDOWN_DEADLINE_S, exit=True)
        if executor is not None and node is not None:
            executor.remove_node(node)
            # The events executor unregisters a removed node's callbacks, and drops the
            # events still queued for them (which hold the node's handles), only when it
            # next runs its queue.
            for _ in range(_DRAIN_SPINS if rclpy.ok() else 0):
                executor.spin_once(timeout_sec=0.0)
        # Nothing spins any more: the node's last work (the recorder closes its bag) comes
        # before rclpy's teardown, whose waits are the part that hangs now and then.
        if node is not None and hasattr(node, 'finish'):
            node.finish()
        faulthandler.cancel_dump_traceback_later()
        _tear_down_or_exit(executor, node)


def _tear_down_or_exit(executor, node) -> None:
    """Shut the executor down, destroy the node, shut rclpy down; if that hangs, exit 0: the work is done.

    rclpy's destroy_node waits until nothing uses the node's handles; with the events executor
    it waited for ever now and then (about 1 stop in 50 graph runs), and a hard deadline then
    ended the process as if it had crashed. The executor goes before the node (destroying a
    node its executor still holds spun forever once).
    """
    if node is None:            # it was never made: the error that stopped it is the exit's to report
        rclpy.try_shutdown()
        return

    def tear_down() -> None:
        if executor is not None:
            executor.shutdown(timeout_sec=TEARDOWN_DEADLINE_S / 2)
        node.destroy_node()
        rclpy.try_shutdown()
    teardown = threading.Thread(target=tear_down, daemon=True)
    teardown.start()
    teardown.join(TEARDOWN_DEADLINE_S)
    if teardown.is_alive():
        sys.stderr.write(f'{node.get_name()}: rclpy did not shut down within {TEARDOWN_DEADLINE_S} s; '
                         'exiting without it\n')
        sys.stderr.flush()
        sys.stdout.flush()
        os._exit(0)


def _begin_stop(stop: threading.Event) -> None:
    """Ask the spin loop to stop, with a hard exit if it never gets there (a callback that hangs)."""
    faulthandler.dump_traceback_later(2 * SHUTDOWN_DEADLINE_S, exit=True)
    stop.set()


def _stop_without_parent(stop: threading.Event, parent: int) -> None:
    """Stop the node once its parent is gone (the process is then adopted: a new parent id)."""
    while not stop.is_set():
        time.sleep(PARENT_POLL_S)
        if os.getppid() != parent:
            _begin_stop(stop)
