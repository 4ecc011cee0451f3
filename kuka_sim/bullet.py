"""PyBullet, imported and connected without its console noise: its build banner ("pybullet build time: ...") and
the "argv[0]=" line of every DIRECT connection are written by C code to the process's standard output, through
the nodes' logs, the progress bars and the command's own report. Every module of the simulator takes ``pb`` and
its clients from here."""
from __future__ import annotations

import contextlib
import ctypes
import os
import sys

_LIBC = ctypes.CDLL(None)


@contextlib.contextmanager
def c_output_silenced():
    """File descriptors 1 and 2 point at /dev/null while the block runs (C-level prints too: the banner goes to
    stderr, "argv[0]=" to stdout). Python's streams and C's stdio buffers are flushed before the descriptors come
    back, so nothing written before is lost and nothing written inside comes out later (a pipe buffers it). An
    exception raised inside still reaches the caller, and is printed once the descriptors are back."""
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    _LIBC.fflush(None)
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        _LIBC.fflush(None)
        for fd, copy in zip((1, 2), saved):
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)


with c_output_silenced():
    import pybullet as pb
import pybullet_data  # noqa: E402
from pybullet_utils import bullet_client  # noqa: E402

DATA = pybullet_data.getDataPath()
"""pybullet_data's folder: the arm, the table, the blocks."""


class Client(bullet_client.BulletClient):
    """pybullet's BulletClient, whose clean-up also survives a construction that a signal cut short: without a
    connection yet it has nothing to disconnect (BulletClient's own ``__del__`` then printed an AttributeError
    traceback on a Ctrl-C during a node's start)."""

    _client = -1


def direct_client() -> bullet_client.BulletClient:
    """A new physics client without a window (DIRECT), its "argv[0]=" line silenced."""
    with c_output_silenced():
        return Client(connection_mode=pb.DIRECT)


__all__ = ["DATA", "Client", "bullet_client", "c_output_silenced", "direct_client", "pb", "pybullet_data"]
