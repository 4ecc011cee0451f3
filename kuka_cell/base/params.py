"""Parameter specifications shared by a node's declarations and its ``--help`` text (no rclpy)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter: name, default (its type is the parameter's type), description, limits."""

    name: str
    default: object
    description: str
    choices: tuple = ()
    min: float | None = None
    max: float | None = None
    read_only: bool = False

    def check(self, value) -> str | None:
        """None when ``value`` is acceptable, else the reason it is refused."""
        expected = type(self.default)
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, expected) or (expected is int and isinstance(value, bool)):
            return f"{self.name} must be {expected.__name__}, got {type(value).__name__}"
        if self.choices and value not in self.choices:
            return f"{self.name} must be one of {list(self.choices)}, got {value!r}"
        if isinstance(value, float) and value != value:
            return f"{self.name} must not be NaN"
        if self.min is not None and value < self.min:
            return f"{self.name} must be >= {self.min}, got {value}"
        if self.max is not None and value > self.max:
            return f"{self.name} must be <= {self.max}, got {value}"
        return None


def help_text(specs: list[ParamSpec]) -> str:
    lines = ["ROS parameters (set with --ros-args -p name:=value):"]
    for s in specs:
        limits = []
        if s.choices:
            limits.append("one of " + "|".join(str(c) for c in s.choices))
        if s.min is not None or s.max is not None:
            limits.append(f"range [{s.min if s.min is not None else '-inf'}, {s.max if s.max is not None else 'inf'}]")
        if s.read_only:
            limits.append("read-only")
        extra = f" ({'; '.join(limits)})" if limits else ""
        lines.append(f"  {s.name} ({type(s.default).__name__}, default {s.default!r}){extra}\n      {s.description}")
    return "\n".join(lines)


def busy_wait_spec(waits_for: str) -> ParamSpec:
    """The ``busy_wait_us`` parameter of a lockstep node (kuka_cell.base.fast_spin.FastSpinner's ``busy_wait``)."""
    return ParamSpec("busy_wait_us", 0, f"poll for {waits_for} this many microseconds before sleeping (latency for "
                     "CPU: keeps the core awake for a peer that answers fast; 0: sleep at once)",
                     min=0, max=100_000, read_only=True)
