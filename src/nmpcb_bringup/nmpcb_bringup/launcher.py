"""Start each node as its own OS process, as `ros2 launch` would, without needing `launch`.

Children get the chosen parameter file, their log lines prefixed with the node name, and are
stopped together: on Ctrl-C, at the end of a run, or as soon as any of them dies. They are
tied to this process with PR_SET_PDEATHSIG, so a killed launcher leaves no orphans.
"""
from __future__ import annotations

import contextlib
import ctypes
import fcntl
import itertools
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, Iterator, List, Optional, TextIO, Tuple

import yaml

from nmpcb_common.signals import PARENT_DEATH_SIGNAL, STOP_SIGNALS

DEFAULT_DOMAIN_ID = '42'
# The domains `own_domain` hands out: not 0 (every robot's default) nor the demo's default, and
# below 101, where the ports of a domain stay under Linux's ephemeral range (another socket may
# hold those).
OWN_DOMAINS = tuple(d for d in range(1, 101) if d != int(DEFAULT_DOMAIN_ID))
_PR_SET_PDEATHSIG = 1
# Where each process starts its search: spread by pid, then on by one each time.
_next_domain = itertools.count(os.getpid() * 7)


def ros_environment(base: Optional[Dict[str, str]] = None, domain_id: Optional[int] = None) -> Dict[str, str]:
    """Return the environment for nodes: loopback-only discovery and a domain of our own.

    Both unless the user chose them, so a demo never commands somebody's robot on the LAN.
    """
    env = dict(os.environ if base is None else base)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    else:
        env.setdefault('ROS_DOMAIN_ID', DEFAULT_DOMAIN_ID)
    env.setdefault('PYTHONUNBUFFERED', '1')
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    return env


@contextlib.contextmanager
def own_domain() -> Iterator[int]:
    """Hold, within the block, a ROS domain id that no other graph, test or bench of this machine holds.

    A lock file per id (flock: the kernel lets go with the process), so that the graphs of
    parallel tests, bench workers and sweeps on one machine never meet; each hold starts the
    search at the next id, so that nothing left of one graph reaches the next.
    """
    locks = Path(tempfile.gettempdir()) / 'nmpcb-ros-domains'
    locks.mkdir(exist_ok=True)
    first = next(_next_domain)
    for k in range(len(OWN_DOMAINS)):
        domain = OWN_DOMAINS[(first + k) % len(OWN_DOMAINS)]
        with open(locks / f'{domain}.lock', 'w') as lock:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                continue
            yield domain
            return
    raise RuntimeError(f'every ROS domain of {OWN_DOMAINS[0]}-{OWN_DOMAINS[-1]} is taken on this machine')


@contextlib.contextmanager
def interrupted_by_signals(ignore: Callable[[], bool] = lambda: False):
    """Within the block, SIGINT, SIGTERM and SIGHUP raise KeyboardInterrupt (unless `ignore()`).

    Whatever this process inherited: a process started in the background by a non-interactive
    shell inherits SIGINT as ignored, and Python then installs no handler for it.
    """
    if threading.current_thread() is not threading.main_thread():
        # Signals reach the main thread only (a bench job on a Dask worker's thread): that
        # thread's owner stops the run.
        yield
        return

    def handler(signum, frame) -> None:
        if not ignore():
            raise KeyboardInterrupt
    previous = {sig: signal.signal(sig, handler) for sig in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


@dataclass
class NodeSpec:
    name: str
    module: str
    params_file: Optional[Path] = None
    parameters: Dict[str, object] = field(default_factory=dict)
    remappings: Dict[str, str] = field(default_factory=dict)
    namespace: str = ''
    # Added to the process's nice value: a background node (the recorder) then yields the CPU
    # to the sensing-planning-control chain when the cores are busy.
    niceness: int = 0
    # The cores the process may run on (None: any), to run the graph on a small CPU budget.
    cpus: Optional[Tuple[int, ...]] = None
    # A parameter file laid over params_file (a simulator profile, config/profiles/).
    profile: Optional[Path] = None

    def command(self, overrides_dir: Path) -> List[str]:
        """Return the node's command line.

        Per-run parameters go into a second parameter file under the node's own name, since rcl
        ranks a node's YAML section above any `-p`.
        """
        cmd = [sys.executable, '-m', self.module, '--ros-args', '-r', f'__node:={self.name}']
        if self.namespace:
            cmd += ['-r', f'__ns:={self.namespace}']
        for params_file in (self.params_file, self.profile):
            if params_file is not None:
                cmd += ['--params-file', str(params_file)]
        if self.parameters:
            overrides = overrides_dir / f'{self.name}.overrides.yaml'
            overrides.write_text(yaml.safe_dump({self.name: {'ros__parameters': self.parameters}}))
            cmd += ['--params-file', str(overrides)]
        for source, target in self.remappings.items():
            cmd += ['-r', f'{source}:={target}']
        return cmd


def _child_setup(spec: 'NodeSpec') -> Callable[[], None]:
    def setup() -> None:
        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, PARENT_DEATH_SIGNAL)   # stop with the launcher
        if spec.niceness:
            os.nice(spec.niceness)
        if spec.cpus:
            os.sched_setaffinity(0, spec.cpus)
    return setup


class ProcessGroup:
    """The running graph. Use as a context manager; `stop()` is idempotent."""

    def __init__(self, env: Optional[Dict[str, str]] = None, output: TextIO = sys.stdout,
                 log_dir: Optional[Path] = None):
        self.env = ros_environment() if env is None else env
        self.output = output
        self.log_dir = log_dir
        self.processes: Dict[str, subprocess.Popen] = {}
        self._threads: List[threading.Thread] = []
        self._lock = threading.Lock()
        self._overrides_dir = tempfile.TemporaryDirectory(prefix='nmpcb-params-')
        self._stopping = False
        self._signalled = False

    def __enter__(self) -> 'ProcessGroup':
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self, spec: NodeSpec) -> subprocess.Popen:
        if spec.name in self.processes:
            raise ValueError(f'node {spec.name!r} already started')
        proc = subprocess.Popen(spec.command(Path(self._overrides_dir.name)), env=self.env, stdin=subprocess.DEVNULL,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                bufsize=1, preexec_fn=_child_setup(spec), start_new_session=True)
        self.processes[spec.name] = proc
        log_file = open(self.log_dir / f'{spec.name}.log', 'w') if self.log_dir else None
        thread = threading.Thread(target=self._pump, args=(spec.name, proc, log_file), daemon=True)
        thread.start()
        self._threads.append(thread)
        return proc

    def _pump(self, name: str, proc: subprocess.Popen, log_file) -> None:
        for line in proc.stdout:
            with self._lock:
                self.output.write(f'[{name}] {line}')
                self.output.flush()
            if log_file:
                log_file.write(line)
                log_file.flush()
        if log_file:
            log_file.close()

    def dead(self) -> Dict[str, int]:
        """Children that have exited, with their exit codes."""
        return {n: p.returncode for n, p in self.processes.items() if p.poll() is not None}

    def wait(self, done: Callable[[], bool], timeout: float, poll: float = 0.1) -> bool:
        """Wait until done() or a child dies or the timeout passes; True only for done()."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if done():
                return True
            if self.dead():
                return False
            time.sleep(poll)
        return False

    def stopped_by_signals(self):
        """Let SIGINT, SIGTERM and SIGHUP stop the graph, whatever this process inherited.

        Within the block the first signal raises KeyboardInterrupt, and the caller stops the
        graph. Signals once the stop has begun do not cut it short: its own deadlines end it,
        and the recorder gets to close its bag; `signalled` keeps that one came (a run that was
        ending anyway is still the last one a bench runs).
        """
        def stopping() -> bool:
            already = self._stopping or self._signalled
            self._signalled = True
            if already:
                print('already stopping the graph', file=sys.stderr)
            return already
        return interrupted_by_signals(ignore=stopping)

    @property
    def signalled(self) -> bool:
        """Whether a stop signal came within `stopped_by_signals`."""
        return self._signalled

    def signal(self, name: str, sig: int) -> None:
        proc = self.processes[name]
        if proc.poll() is None:
            os.killpg(proc.pid, sig)

    def stop(self, grace: float = 5.0) -> Dict[str, int]:
        """SIGINT every child, then SIGTERM, then SIGKILL; returns each child's exit code."""
        self._stopping = True
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            alive = [n for n, p in self.processes.items() if p.poll() is None]
            if not alive:
                break
            for name in alive:
                try:
                    self.signal(name, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            for name in alive:
                try:
                    self.processes[name].wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        for thread in self._threads:
            thread.join(timeout=1.0)
        self._overrides_dir.cleanup()
        return {n: p.returncode for n, p in self.processes.items()}


def crashed(exit_codes: Dict[str, int]) -> Dict[str, int]:
    """Children that did not end cleanly (0, or killed by the SIGINT/SIGTERM we sent)."""
    clean = {0, -signal.SIGINT, -signal.SIGTERM, 130, 143}
    return {n: c for n, c in exit_codes.items() if c not in clean}
