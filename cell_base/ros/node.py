"""Helpers shared by the nodes: parameter declaration from ParamSpecs, the standard main()."""
from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Callable

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.utilities import remove_ros_args

from cell_base import signals
from cell_base.params import ParamSpec, help_text, set_parameters
from cell_base.ros.fast_spin import FastSpinner, can_fast_spin


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    d = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(str(c) for c in spec.choices)
    if isinstance(spec.default, bool):
        return d
    if isinstance(spec.default, int) and (spec.min is not None or spec.max is not None):
        d.integer_range = [IntegerRange(from_value=int(spec.min if spec.min is not None else -(2**63)),
                                        to_value=int(spec.max if spec.max is not None else 2**63 - 1), step=0)]
    elif isinstance(spec.default, float) and (spec.min is not None or spec.max is not None):
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.min if spec.min is not None else -1e308),
                                                     to_value=float(spec.max if spec.max is not None else 1e308),
                                                     step=0.0)]
    return d


def declare(node, specs: list[ParamSpec], extra_check: Callable[[dict], str | None] | None = None) -> dict:
    """Declare every spec on ``node`` and refuse later bad values with a reason.

    Returns the current values. ``extra_check`` sees the would-be values of all
    parameters and returns a reason to refuse, or None.
    """
    by_name = {s.name: s for s in specs}
    for s in specs:
        node.declare_parameter(s.name, s.default, descriptor(s))
    values = {s.name: node.get_parameter(s.name).value for s in specs}
    for s in specs:
        reason = s.check(values[s.name])
        if reason:
            raise ValueError(f"bad parameter: {reason}")
    if extra_check:
        reason = extra_check(values)
        if reason:
            raise ValueError(f"bad parameters: {reason}")

    def on_set(params) -> SetParametersResult:
        pending = dict(values)
        for p in params:
            spec = by_name.get(p.name)
            if spec is None:
                continue
            reason = spec.check(p.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            pending[p.name] = p.value
        if extra_check:
            reason = extra_check(pending)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        values.update(pending)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
    return values


def split_ros_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """(our own arguments, the ROS ones) as rclpy splits them: every ``--ros-args ... [--]`` section is
    ROS's, whatever follows a closing ``--`` is ours again (rclpy.utilities.remove_ros_args)."""

    own = remove_ros_args(["_"] + list(argv))[1:]
    ros, inside = [], False
    for a in argv:
        if a == "--ros-args":
            inside = True
        elif inside and a == "--":
            inside = False
            ros.append(a)
            continue
        if inside:
            ros.append(a)
    return own, ros


def parse_cli(argv: list[str] | None, prog: str, description: str, specs: list[ParamSpec]) -> list[str]:
    """Handle --help (listing the ROS parameters); return the arguments for rclpy.init."""
    argv = sys.argv[1:] if argv is None else list(argv)
    own, ros = split_ros_args(argv)
    parser = argparse.ArgumentParser(prog=prog, description=description, epilog=help_text(specs, set_parameters(ros)),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.parse_args(own)
    return [prog] + ros


class NodeExit(Exception):
    """Raised from a callback to end the node with ``code`` after logging ``message`` (e.g. a policy
    that does not fit the topic): run_node prints the message and returns the code."""

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code


def spin(node) -> None:
    """``rclpy.spin(node)`` on an executor of the node's context, woken when that context shuts down
    (:class:`WakeAtShutdown`), or cell_base.ros.fast_spin's lean loop for a node that asks for it (``fast_spin =
    True``: perception_node and agent_node, by their ``spin`` parameter) and whose callback groups allow it."""
    if getattr(node, "fast_spin", False) and can_fast_spin(node):
        spinner = FastSpinner(node, busy_wait=getattr(node, "busy_wait", 0.0))
        try:
            spinner.spin()
        finally:
            spinner.close()
    else:
        executor = SingleThreadedExecutor(context=node.context)
        try:
            with WakeAtShutdown(node.context, executor.wake):
                rclpy.spin(node, executor)
        finally:
            executor.shutdown(timeout_sec=0)


class WakeAtShutdown:
    """Wakes an executor once its context has shut down, within ``period`` s (a context manager).

    rclpy's signal handling triggers the executors' SIGINT guard condition first and shuts the contexts down
    after, from its own thread, without calling their Python ``on_shutdown`` callbacks: an executor that wakes
    on the guard condition in between still finds its context up, waits again, and nothing wakes it any more
    (a node with no timer then never ends). This watch ends that wait."""

    def __init__(self, context, wake: Callable[[], None], period: float = 0.1):
        self.context, self.wake, self.period = context, wake, period
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="wake-at-shutdown", daemon=True)

    def _watch(self) -> None:
        while not self._stop.wait(self.period):
            if not self.context.ok():
                self.wake()
                return

    def __enter__(self) -> WakeAtShutdown:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def ros_init(interrupt: bool = True, **kwargs) -> None:
    """``rclpy.init(**kwargs)`` once the program's own clean stop has taken SIGINT and SIGTERM over
    (``cell_base.signals``): every program of the package starts rclpy through here. ``interrupt``: rclpy's
    handler also raises ``KeyboardInterrupt`` (what the tools' loops catch); without, a node's spin alone ends,
    with ``ExternalShutdownException``, at a point of its own (a ``KeyboardInterrupt`` at any bytecode could cut
    an rclpy object half-made, whose clean-up then prints a traceback)."""
    signals.take_over()
    if not interrupt:
        signals.leave_to_rclpy()
    rclpy.init(**kwargs)


def run_node(factory: Callable[[], object], ros_args: list[str]) -> int:
    """The ros2/examples main(): init, spin, and always destroy the node and shut down.

    Only errors of start-up (building the node: bad parameters, a missing file) are reported
    as one line with exit 2; an error later in the run is a bug and keeps its traceback.
    SIGINT and SIGTERM end the node cleanly with exit 0, also in the middle of a callback or of building the
    node (a publish on the context that the signal has just shut down is not an error then).
    """

    ros_init(interrupt=False, args=ros_args)
    node = None
    try:
        try:
            node = factory()
        except (ValueError, OSError, InvalidParameterValueException, InvalidParameterTypeException) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except (KeyboardInterrupt, ExternalShutdownException):
            return 0  # a signal while the node was being built
        except Exception:
            if rclpy.ok():
                raise
            return 0  # a signal shut the context down while the node was being built (its first publish): a clean stop
        if not rclpy.ok():  # a signal while the node was being built: an executor on that context fails half-made
            return 0
        try:
            spin(node)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except NodeExit as exc:
            print(f"error: {exc}", file=sys.stderr)
            return exc.code
        except Exception:
            if rclpy.ok():
                raise
            # the context was shut down (a signal) while a callback was publishing: a clean stop
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
