"""Clean stops from a program's first instant (no rclpy; the first thing a program of the package runs).

While a program of the package is still importing (torch alone takes seconds) no code of its own is there to
catch Ctrl-C: Python would print a ``KeyboardInterrupt`` traceback, and SIGTERM would kill it. So the first
statement of ``cell_base`` (which every top-level package imports first) checks whether this process is one of
the package's programs (``kuka-cell``, a node's executable, ``python -m`` one of its modules); if so, SIGINT and
SIGTERM end it at once with exit 0 and no traceback: nothing has started that needs closing (an exception raised
from the handler instead would be turned into an ImportError by a C extension that is being imported).
:func:`take_over` hands both signals back to the program's own handling (a ``KeyboardInterrupt``, which rclpy,
the learner and the tools turn into their clean stops) just before it starts its work: ``kuka-cell`` before it
runs a command, ``cell_base.ros.node.ros_init`` before rclpy.init.

What comes before the package's first statement is Python's own start (about 0.1 s on a 2-core machine): a
signal then gets Python's default behaviour. ``KUKA_CELL_READY_FILE``, when set, names a file that a program
touches once its clean stop is in place, for a supervisor (or a test) that must know.

Only small standard-library modules are used here, so that this runs within milliseconds.
"""
import os
import signal
import sys
import threading

PROGRAMS = ("kuka-cell", "sim_node", "perception_node", "agent_node", "arm_bridge_node", "bag_record", "bag_play")
"""The package's executables, setup.py's console scripts (test_setup checks the list)."""


def started_as_program() -> bool:
    """Whether this process is one of the package's programs: an executable of :data:`PROGRAMS`, or ``python -m``
    of one of its modules (while Python locates that module, ``sys.argv[0]`` is ``-m``)."""
    argv0 = sys.argv[0] if sys.argv else ""
    return argv0 == "-m" or os.path.basename(argv0) in PROGRAMS


_program = False  # whether this process is a program of the package (stop_cleanly ran)


def _stop(signum, frame):
    os._exit(0)


def stop_cleanly() -> None:
    """SIGINT and SIGTERM end the program at once with exit 0, no traceback (until :func:`take_over`)."""
    global _program
    _program = True
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stop)
    ready = os.environ.get("KUKA_CELL_READY_FILE")
    if ready:
        with open(ready, "a"):
            pass


def take_over() -> None:
    """SIGINT and SIGTERM raise ``KeyboardInterrupt`` again: the program's own clean stop takes them from here
    (call it just before ``rclpy.init`` or the work itself). Only in the main thread, where handlers live."""
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is _stop:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.default_int_handler)


def leave_to_rclpy() -> None:
    """A node program: SIGINT and SIGTERM to their default action just before ``rclpy.init``, whose handler then
    shuts the context down and calls no Python handler (it calls the one it replaces unless that is the default):
    the node's spin ends with ``ExternalShutdownException`` where the executor checks, never with a
    ``KeyboardInterrupt`` inside rclpy. Only in a program of the package, in its main thread."""
    if _program and threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)
