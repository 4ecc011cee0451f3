"""agent_node's check of the cell it drives: does the simulator's X_grip match the policy's?

Before its first command to a Kuka cell, agent_node asks the node that publishes ``cell_state`` for its
``grasp_point`` parameter (``get_parameters``). A sim whose X_grip is not the one the policy was trained
with (its card) is an error that says which to start; a driver with no such parameter (a real arm's, a
bag) is not checked, after at most ``cell_check_timeout``.
"""
from __future__ import annotations

import time

from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters

from cell_base.ros.contract import CELL_STATE
from cell_base.ros.node import NodeExit


class GraspPointCheck:
    """The question to the cell_state publisher, asked once, answered without blocking the node."""

    def __init__(self, node, want: str, timeout: float):
        self.node, self.want, self.timeout = node, want, timeout
        self.done = not want  # a policy without a grasp point has nothing to check
        self.sim = ""
        self.client = self.future = None
        self.deadline = 0.0

    def passed(self) -> bool:
        """True once the sim's grasp_point is known to be the policy's, or cannot be known; False while the
        question is out. Raises NodeExit on a mismatch."""
        if self.done:
            return True
        if self.client is None and not self._ask():
            return True
        if self.future is None:
            return self._send()
        if not self.future.done():
            return False
        self.done = True
        values = self.future.result().values
        self.node.destroy_client(self.client)
        got = values[0].string_value if values and values[0].type == ParameterType.PARAMETER_STRING else None
        if got is None:
            self.node.get_logger().info(f"{self.sim} has no grasp_point parameter: not checked")
        elif got != self.want:
            raise NodeExit(f"the policy was trained on cells with grasp_point={self.want} and {self.sim} runs "
                           f"grasp_point={got} (X_grip elsewhere: other observations); start the sim with "
                           f"-p grasp_point:={self.want}")
        return True

    def _ask(self) -> bool:
        """A client for the cell_state publisher's get_parameters; False when there is no publisher to ask."""
        node = self.node
        pubs = node.get_publishers_info_by_topic(node.resolve_topic_name(CELL_STATE))
        if not pubs:
            return False  # (a message from a publisher already gone: nothing to ask; asked again next time)
        self.sim = f"{pubs[0].node_namespace.rstrip('/')}/{pubs[0].node_name}"
        self.client = node.create_client(GetParameters, f"{self.sim}/get_parameters")
        self.deadline = time.monotonic() + self.timeout
        return True

    def _send(self) -> bool:
        if self.client.service_is_ready():
            self.future = self.client.call_async(GetParameters.Request(names=["grasp_point"]))
        elif time.monotonic() > self.deadline:
            self.node.get_logger().info(f"{self.sim} answers no get_parameters: its grasp_point is not checked")
            self.done = True
        return self.done
