"""The signals that stop a node or a graph, shared by the launcher and every node (no rclpy here)."""
import signal

# What stops a graph or a node: Ctrl-C, a supervisor's stop, a closed terminal.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
# What a launcher's children get when it dies (PR_SET_PDEATHSIG). Not a stop signal: the kernel
# sends it again each time the orphan is handed to another of the dying launcher's threads, and
# those repeats must not count as a person's second signal (which exits without closing the bag).
# Its default action, before a node handles it, ends the process as SIGTERM's would.
PARENT_DEATH_SIGNAL = signal.SIGUSR1
