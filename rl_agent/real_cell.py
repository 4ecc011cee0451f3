"""The agent's own episodes on a real cell (no rclpy): where no simulator says when an episode starts or ends.

A real cell has cameras, the arm's joint states and a goal, not ``cell_state`` or ``episode_events``. So the
agent keeps its episodes itself, from what a real cell can give:

- an episode starts with a new goal (``goal_latent`` of a newer stamp: its latents from that stamp on belong to
  it), or when asked (the ``start_episode`` service: from the next latent on), or when the stamps start a new
  timeline (a restarted camera driver or simulator; ``cell_base.timeline``);
- it ends when the latent distance to the goal, ||z_t - z_goal||, falls under ``goal_distance`` (when that is
  > 0: the agent's own judgement that it is there), or when it has answered ``max_steps - 1`` observations (the
  episodes it was trained on had ``max_steps`` observations, the last of which is not answered);
- after the end it sends nothing until the next start: the arm bridge then holds the arm still.

Each latent is answered at most once, never one older than the newest one answered, and never one stamped
before its episode began.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell_base.timeline import jumped_back


@dataclass
class Step:
    """A latent to answer: its episode (counted from 1) and its index in that episode (1 = first)."""

    episode: int
    step: int


@dataclass
class RealEpisodes:
    """See the module docstring."""

    max_steps: int
    goal_distance: float = 0.0
    episode: int = 0
    steps: int = 0  # observations answered in this episode
    ended: str = "waiting for a goal or start_episode"
    start: tuple[int, int] | None = None  # latents stamped from here on belong to this episode
    start_next: bool = False  # start_episode: the next latent starts the episode
    last: tuple[int, int] | None = None  # the newest latent stamp seen
    goal_stamp: tuple[int, int] | None = None

    def new_goal(self, stamp: tuple[int, int]) -> bool:
        """A goal latent; True when it starts an episode (a newer goal than the current one)."""
        if self.goal_stamp is not None and stamp <= self.goal_stamp and not jumped_back(self.goal_stamp, stamp):
            return False
        self.goal_stamp = stamp
        self._begin(stamp)
        return True

    def trigger(self) -> None:
        """``start_episode``: a new episode from the next latent on."""
        self.start_next = True

    def _begin(self, stamp: tuple[int, int] | None) -> None:
        self.episode += 1
        self.steps, self.ended, self.start, self.start_next = 0, "", stamp, False

    def judge(self, stamp: tuple[int, int], z: np.ndarray, z_goal: np.ndarray | None) -> Step | str:
        """The step a latent answers, or why it is not answered (a string)."""
        if jumped_back(self.last, stamp):
            self._begin(stamp)  # a new timeline: whatever ran before is over, its goal's stamp too
            self.goal_stamp = None
        elif self.last is not None and stamp <= self.last:
            return "not newer than a latent already seen"
        self.last = stamp
        if self.start_next:
            self._begin(stamp)
        if self.ended:
            return f"episode {self.episode} is over ({self.ended})" if self.episode else self.ended
        if self.start is not None and stamp < self.start:
            return "stamped before the episode began"
        if self.goal_distance > 0 and z_goal is not None:
            d = float(np.linalg.norm(np.asarray(z) - np.asarray(z_goal)))
            if d < self.goal_distance:
                self.ended = f"at the goal: latent distance {d:.3f} < {self.goal_distance:g}"
                return self.ended
        if self.steps >= self.max_steps - 1:
            self.ended = f"step limit: {self.steps} observations answered"
            return self.ended
        self.steps += 1
        return Step(self.episode, self.steps)
