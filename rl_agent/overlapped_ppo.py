"""PPO whose rollout gives the environments their next actions before it files the step they just answered.

stable-baselines3's ``collect_rollouts`` does, for every step: the policy's forward pass, ``env.step``
(send the actions, wait for the answers), then the step's bookkeeping (callbacks, the episode-info buffer,
the timeout bootstrap of SB3's issue #633 (https://github.com/DLR-RM/stable-baselines3/issues/633), the
rollout-buffer add). While it files a step, the environments wait for their next action; while they step, the
learner waits for them. Where the environments run elsewhere
(SubprocVecEnv workers, or ``sim_node`` cells through the ROS graph: ``rl_agent.ros.graph_env``), the
bookkeeping of step t can run while they compute step t+1, because nothing in the next action depends on
it: the forward pass needs only the new observation.

:class:`OverlappedPPO` does exactly that and nothing else: the same calls with the same arguments, in an
order that differs only in when a step is filed. So the same seed gives the same rollouts, updates and
parameters as SB3's PPO (``test_agent.py`` trains both and compares every parameter). Three details:

- the last step of a rollout is filed before anything more is sent, since the next action must come from
  the policy the update is about to change;
- a callback that stops training (``on_step`` returns False) finds the next step already in flight: it is
  collected and its observation kept as the one to continue from (as if a step had run unrecorded), so
  the environments and ``_last_obs`` agree if ``learn`` is called again;
- with state-dependent exploration (``use_sde``) it falls back to SB3's loop, whose noise resampling is
  tied to the step count at each forward pass.

With a DummyVecEnv (the environments in the learner's own process) ``step_async`` does no work, so there
is nothing to overlap and the loop costs what SB3's does. ``bench/agent_speed.py`` measures it: on this
2-core machine it is *slower* than SB3's loop (medians of 3 rounds: 0.93x with 1 graph cell,
0.83x with 2 SubprocVecEnv workers, 0.86x with 2 graph cells), because there is no idle CPU for the overlap:
the bookkeeping then competes with the environments it was meant to hide behind. So it is opt-in
(``train-agent --rollout-loop overlapped``), for environments on CPUs of their own.
"""
from __future__ import annotations

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.utils import obs_as_tensor


class OverlappedPPO(PPO):
    """stable-baselines3 PPO with :func:`collect_rollouts` overlapping a step's bookkeeping with the next step."""

    def _act(self, obs):
        with th.no_grad():
            actions, values, log_probs = self.policy(obs_as_tensor(obs, self.device))
        actions = actions.cpu().numpy()
        clipped_actions = actions
        if isinstance(self.action_space, spaces.Box):
            if self.policy.squash_output:
                clipped_actions = self.policy.unscale_action(clipped_actions)
            else:
                clipped_actions = np.clip(actions, self.action_space.low, self.action_space.high)
        return actions, values, log_probs, clipped_actions

    def _file_step(self, callback, rollout_buffer, actions, values, log_probs, clipped_actions, new_obs, rewards,
                   dones, infos) -> bool:
        """SB3's bookkeeping of one answered step, in SB3's order (False: a callback stopped training). Its
        locals carry SB3's names, for callbacks that read them (``self.locals["infos"]``, ...)."""
        env = self.env
        self.num_timesteps += env.num_envs
        callback.update_locals(locals())
        if not callback.on_step():
            return False
        self._update_info_buffer(infos, dones)
        if isinstance(self.action_space, spaces.Discrete):
            actions = actions.reshape(-1, 1)
        for idx, done in enumerate(dones):  # timeout bootstrap, SB3 issue #633 (https://github.com/DLR-RM/stable-baselines3/issues/633)
            if done and infos[idx].get("terminal_observation") is not None \
                    and infos[idx].get("TimeLimit.truncated", False):
                terminal_obs = self.policy.obs_to_tensor(infos[idx]["terminal_observation"])[0]
                with th.no_grad():
                    terminal_value = self.policy.predict_values(terminal_obs)[0]
                rewards[idx] += self.gamma * terminal_value
        rollout_buffer.add(self._last_obs, actions, rewards, self._last_episode_starts, values, log_probs)
        self._last_obs = new_obs
        self._last_episode_starts = dones
        return True

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:
        if self.use_sde:
            return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        assert self._last_obs is not None, "No previous observation was provided"
        self.policy.set_training_mode(False)
        rollout_buffer.reset()
        callback.on_rollout_start()
        n_steps = 0
        step = self._act(self._last_obs)  # (actions, values, log_probs, clipped actions)
        env.step_async(step[3])
        while True:
            new_obs, rewards, dones, infos = env.step_wait()
            n_steps += 1
            last = n_steps >= n_rollout_steps
            following = None
            if not last:  # the next action needs only the new observation: send it, then file this step
                following = self._act(new_obs)
                env.step_async(following[3])
            if not self._file_step(callback, rollout_buffer, *step, new_obs, rewards, dones, infos):
                if following is not None:  # the step in flight: collect it, continue from where the envs are
                    self._last_obs, _, self._last_episode_starts, _ = env.step_wait()
                return False
            if last:
                break
            step = following
        with th.no_grad():
            values = self.policy.predict_values(obs_as_tensor(new_obs, self.device))
        rollout_buffer.compute_returns_and_advantage(last_values=values, dones=dones)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True
