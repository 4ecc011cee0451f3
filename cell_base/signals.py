"""Clean stops from a program's first instant (no rclpy; the first thing a program of the package imports).

While a program of the package is still importing (torch alone takes seconds) no code of its own is there to
catch Ctrl-C: Python would print a ``KeyboardInterrupt`` traceback, and SIGTERM would kill it. So when
``cell_base`` is first imported by a program (``kuka-cell``, a node's executable, ``python -m`` one of the
package's modules), SIGINT and SIGTERM end it at once with exit 0 and no traceback: nothing has started that
needs closing (an exception raised from the handler instead would be turned into an ImportError by a C
extension that is being imported). :func:`take_over` hands both signals back to the program's own handling (a
``KeyboardInterrupt``, which rclpy, the learner and the tools turn into their clean stops) just before it starts
its work: ``kuka-cell`` before it runs a command, ``cell_base.ros.node.ros_init`` before rclpy.init.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
from pathlib import Path

from cell_base.processes import NODE_MODULES

PROGRAMS = ("kuka-cell", *NODE_MODULES)
"""The package's executables: ``kuka-cell`` and the nodes' (setup.py's console scripts)."""


def started_as_program() -> bool:
    """Whether this process is one of the package's programs: an executable of :data:`PROGRAMS`, or ``python -m``
    of one of its modules (while Python locates that module, ``sys.argv[0]`` is ``-m``)."""
    argv0 = sys.argv[0] if sys.argv else ""
    return argv0 == "-m" or Path(argv0).name in PROGRAMS


def _stop(signum, frame):
    os._exit(0)


def stop_cleanly() -> None:
    """SIGINT and SIGTERM end the program at once with exit 0, no traceback (until :func:`take_over`)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stop)


def take_over() -> None:
    """SIGINT and SIGTERM raise ``KeyboardInterrupt`` again: the program's own clean stop takes them from here
    (call it just before ``rclpy.init`` or the work itself). Only in the main thread, where handlers live."""
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is _stop:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.default_int_handler)
