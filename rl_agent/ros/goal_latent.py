"""agent_node's goal latent: a goal-conditioned latent policy observes [z_t, z_goal], and z_goal comes on its
own topic (perception_node's ``goal_latent``), so each observation waits until this episode's goal is here."""
from __future__ import annotations

import numpy as np

from cell_base.ros.node import NodeExit
from rl_agent.latent import policy_input


class GoalLatent:
    """The latest goal latent, and the policy input built from it and an observation."""

    def __init__(self, goal_input: str, logger, topic: str):
        self.goal_input, self.logger, self.topic = goal_input, logger, topic
        self.latest: tuple | None = None  # (z_goal, model_id, stamp) from perception_node's goal_latent
        self._wait_logged = False

    def update(self, mean, model_id: str, stamp: tuple[int, int]) -> None:
        self.latest = (np.asarray(mean, dtype=np.float64), model_id, stamp)

    @property
    def z(self) -> np.ndarray | None:
        return None if self.latest is None else self.latest[0]

    def input_for(self, latent: np.ndarray, model_id: str, episode_start: tuple | None):
        """The policy's input: the latent with this episode's goal latent; None (held) while that has not come."""
        # sim_node stamps a new episode's goal images with its first step's stamp: a goal latent older than
        # the episode's first observation is the last episode's (this one's is on its way, on another topic)
        goal = self.latest
        if goal is None or (episode_start is not None and goal[2] < episode_start):
            if not self._wait_logged:
                self._wait_logged = True
                self.logger.warning(f"waiting (no command sent): a goal-conditioned policy and no {self.topic} of "
                                    "this episode yet")
            return None
        self._wait_logged = False
        if goal[1] != model_id:
            raise NodeExit(f"the goal latent comes from VAE {goal[1]!r} and the latent from {model_id!r}: one "
                           "perception_node must publish both")
        return policy_input(latent, goal[0], True, self.goal_input)
