"""When a stamp starts a new timeline (no rclpy).

Every node matches a step's messages by ``header.stamp``, and stamps only grow while one simulator
runs. A stamp more than ``NEW_TIMELINE_S`` older than the last one a node acted on is not a late
message but a new timeline: a restarted simulator (its clock starts at 0), a bag played again from
its start, or the first real stamp after one far in the future. docs/interfaces.md ("Restarts")
says what each node does then.
"""
from __future__ import annotations

NEW_TIMELINE_S = 1.0
"""How far (s) a stamp may lie behind the last one acted on and still be a late message of the same timeline."""


def stamp_seconds(stamp: tuple[int, int]) -> float:
    """A (sec, nanosec) stamp in seconds."""
    return stamp[0] + stamp[1] * 1e-9


def jumped_back(last: tuple[int, int] | None, stamp: tuple[int, int], limit: float = NEW_TIMELINE_S) -> bool:
    """True when ``stamp`` starts a new timeline after ``last`` (None: nothing yet, so no)."""
    return last is not None and stamp_seconds(last) - stamp_seconds(stamp) > limit
