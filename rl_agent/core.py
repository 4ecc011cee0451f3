"""The agent's decision logic without ROS: observation in, a safe shift (or a reason to hold) out.

Safety rules, because the same code is meant to drive a real arm:

- an observation of the wrong size or with non-finite values is never acted on;
- an action that comes out non-finite or of the wrong size is never sent;
- every shift is clamped to ``max_shift_xyz`` (metres, per axis) and ``max_shift_yaw`` (rad);
- in realtime mode, an observation older than ``obs_timeout`` seconds (measured from its arrival) is
  not acted on (in lockstep the cell waits, frozen, for the answer to its current observation, so
  that observation cannot go stale; a new one replaces it);
- each observation (episode, step) is answered at most once, and never one older than an observation
  already answered (a late message, a previous episode's step), unless it starts a new timeline: its
  stamp jumped back (``cell_base.timeline``), or it is a fresh simulator's first step (episode 1,
  step 1), since a restarted simulator counts its episodes from 1 again.

Every refusal is counted by reason (``held``), so the node can log once per burst and report.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from cell_base.timeline import jumped_back
from rl_agent.policy import Policy, PolicyError


@dataclass
class Decision:
    """Either ``shift`` (send it, answering ``step``) or ``hold`` with a reason."""

    shift: np.ndarray | None
    step: int
    reason: str = ""

    @property
    def hold(self) -> bool:
        return self.shift is None


class AgentCore:
    def __init__(self, policy: Policy, max_shift_xyz: float = 0.1, max_shift_yaw: float = 0.5,
                 obs_timeout: float = 1.0, deterministic: bool = True):
        if not (max_shift_xyz > 0 and max_shift_yaw > 0 and obs_timeout > 0):
            raise ValueError("max_shift_xyz, max_shift_yaw and obs_timeout must be > 0")
        self.policy = policy
        n = policy.action_size
        self.limits = np.array([max_shift_xyz] * 3 + [max_shift_yaw])[:n] if n == 4 else np.full(n, max_shift_yaw)
        self.obs_timeout = float(obs_timeout)
        self.deterministic = deterministic
        self.answered: tuple[int, int] | None = None  # (episode_id, step) last answered
        self.answered_stamp: tuple[int, int] | None = None  # its stamp
        self.timelines = 1  # how many timelines the answered stamps have had
        self.held: Counter = Counter()
        self.sent = 0

    def space_mismatch(self, space: str, size: int) -> str | None:
        """A reason when the topic's observation is not what the policy was trained on, else None."""
        want = self.policy.env_kwargs.get("observation_space")
        if self.policy.card.get("config", {}).get("obs") == "latent":
            want = "latent"
        if want and space and space != want:
            return f"the policy was trained on '{want}' features but the topic carries '{space}'"
        if size != self.policy.obs_size and not (want == "all" and size < self.policy.obs_size):
            return f"the policy takes {self.policy.obs_size} values but the topic carries {size}"
        return None

    def _hold(self, step: int, reason: str) -> Decision:
        self.held[reason.split(":")[0]] += 1
        return Decision(None, step, reason)

    def decide(self, data, episode_id: int, step: int, received_at: float, now: float,
               lockstep: bool = True, stamp: tuple[int, int] = (0, 0)) -> Decision:
        first = (episode_id, step) == (1, 1) and self.answered != (1, 1)
        if self.answered is not None and (jumped_back(self.answered_stamp, stamp) or first):
            # a new timeline (its episodes count from 1 again), or a fresh simulator's first step however soon
            # after the last one it came (a late (1, 1) of the same simulator is refused by the simulator)
            self.answered, self.answered_stamp = None, None
            self.timelines += 1
        if self.answered == (episode_id, step):
            return self._hold(step, "already answered: this observation was acted on")
        if self.answered is not None and (episode_id, step) < self.answered:
            return self._hold(step, f"out of order: step {step} of episode {episode_id} is older than the step "
                                    f"answered already ({self.answered[1]} of episode {self.answered[0]})")
        if not lockstep and now - received_at > self.obs_timeout:
            return self._hold(step, f"stale observation: {now - received_at:.2f} s old (obs_timeout {self.obs_timeout} s)")
        obs = np.asarray(data, dtype=np.float64).reshape(-1)
        if self.policy.env_kwargs.get("observation_space") == "all" and obs.size < self.policy.obs_size:
            obs = np.concatenate([obs, np.zeros(self.policy.obs_size - obs.size)])  # padded as in training
        try:
            shift = self.policy.shift(obs, self.deterministic)
        except PolicyError as exc:
            return self._hold(step, f"bad observation or action: {exc}")
        if shift.shape != self.limits.shape or not np.all(np.isfinite(shift)):
            return self._hold(step, f"bad action: {shift.tolist()}")
        shift = np.clip(shift, -self.limits, self.limits)
        self.answered, self.answered_stamp = (episode_id, step), tuple(stamp)
        self.sent += 1
        return Decision(shift, step)
