"""The agent's own episodes on a real cell (rl_agent.real_cell, no rclpy)."""
from __future__ import annotations

import numpy as np

from rl_agent.real_cell import RealEpisodes, Step

Z, GOAL = np.zeros(4), np.ones(4)


def _steps(eps, stamps, z=Z, goal=GOAL):
    return [eps.judge((s, 0), z, goal) for s in stamps]


def test_nothing_is_answered_before_a_goal_or_a_start_and_a_goal_starts_an_episode():
    eps = RealEpisodes(max_steps=5)
    assert all(isinstance(r, str) for r in _steps(eps, [1, 2]))
    assert eps.new_goal((3, 0)) and not eps.new_goal((3, 0))  # the same goal again starts nothing
    out = _steps(eps, [2, 3, 4])
    assert out[0] == "not newer than a latent already seen" and out[1:] == [Step(1, 1), Step(1, 2)]


def test_the_step_limit_ends_an_episode_and_the_next_goal_starts_the_next():
    eps = RealEpisodes(max_steps=4)
    eps.new_goal((1, 0))
    out = _steps(eps, [1, 2, 3, 4, 5])
    assert out[:3] == [Step(1, 1), Step(1, 2), Step(1, 3)] and out[3].startswith("step limit") and "over" in out[4]
    assert eps.new_goal((6, 0))
    assert _steps(eps, [6]) == [Step(2, 1)]


def test_a_latent_stamped_before_its_episode_began_is_not_answered():
    eps = RealEpisodes(max_steps=10)
    eps.new_goal((5, 0))
    assert _steps(eps, [4, 5]) == ["stamped before the episode began", Step(1, 1)]


def test_the_goal_distance_ends_an_episode_at_the_goal():
    eps = RealEpisodes(max_steps=50, goal_distance=0.5)
    eps.new_goal((1, 0))
    assert eps.judge((1, 0), np.zeros(4), GOAL) == Step(1, 1)  # distance 2
    out = eps.judge((2, 0), GOAL - 0.1, GOAL)  # distance 0.2
    assert isinstance(out, str) and out.startswith("at the goal: latent distance 0.200")
    assert isinstance(eps.judge((3, 0), np.zeros(4), GOAL), str)  # over: nothing more


def test_start_episode_starts_one_from_the_next_latent_and_a_new_timeline_starts_afresh():
    eps = RealEpisodes(max_steps=3)
    eps.new_goal((1, 0))
    _steps(eps, [1, 2, 3])  # answered 2, then the limit
    eps.trigger()
    assert _steps(eps, [4, 5]) == [Step(2, 1), Step(2, 2)]
    assert _steps(eps, [0]) == [Step(3, 1)]  # 5 s back: a restarted camera driver or simulator
