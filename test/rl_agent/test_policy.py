"""rl_agent.policy and core: a saved policy as a plain function, the core's safety."""
from __future__ import annotations

import numpy as np
import pytest
from helpers import Fixed

from rl_agent.core import AgentCore
from rl_agent.policy import Policy, PolicyError


def test_policy_matches_sb3_with_vecnormalize(tiny_policy):
    """Our numpy normalisation + predict equals SB3's own VecNormalize.normalize_obs + predict."""
    import pickle

    run, _ = tiny_policy
    policy = Policy(run)
    with open(run / "vecnormalize.pkl", "rb") as f:
        vn = pickle.load(f)
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs = rng.normal(size=policy.obs_size).astype(np.float32)
        ours = policy.act(obs)
        ref, _ = policy.model.predict(vn.normalize_obs(obs[None, :]), deterministic=True)
        np.testing.assert_allclose(ours, np.clip(ref[0], -1, 1), rtol=0, atol=1e-6)
    with pytest.raises(PolicyError, match="takes 138"):
        policy.act(np.zeros(10))
    with pytest.raises(PolicyError, match="non-finite"):
        policy.act(np.full(138, np.nan))


def test_core_never_answers_an_older_step_except_on_a_new_timeline():
    core = AgentCore(Fixed([0.0, 0.0, 0.0, 0.0]))
    obs = np.zeros(138)

    def sent(episode, step, sec):
        return not core.decide(obs, episode, step, 0.0, 0.0, stamp=(sec, 0)).hold

    assert sent(3, 4, 100) and sent(3, 6, 101)
    assert not sent(3, 5, 100) and core.held["out of order"] == 1  # late: older than step 6
    assert not sent(2, 9, 100) and core.held["out of order"] == 2  # an ended episode's step
    assert sent(4, 1, 102)
    assert sent(1, 2, 5) and core.timelines == 2  # stamps 97 s back: a restarted simulator's clock
    assert sent(1, 1, 103) and core.timelines == 3  # a fresh simulator's first step, whatever its stamp
    assert not sent(1, 1, 103) and core.held["already answered"] == 1 and core.timelines == 3


def test_core_clamps_and_holds_bad_input():
    core = AgentCore(Fixed([5.0, -5.0, 0.01, 3.0]), max_shift_xyz=0.05, max_shift_yaw=0.2, obs_timeout=1.0)
    obs = np.zeros(138)
    d = core.decide(obs, 1, 1, received_at=10.0, now=10.1)
    np.testing.assert_allclose(d.shift, [0.05, -0.05, 0.01, 0.2])
    assert core.decide(obs, 1, 1, 10.0, 10.1).hold  # the same observation is answered once
    assert core.decide(obs, 1, 2, received_at=10.0, now=12.0, lockstep=False).reason.startswith("stale observation")
    assert not core.decide(obs, 1, 5, received_at=10.0, now=12.0).hold  # lockstep: the cell waits for this answer
    assert core.decide(np.zeros(12), 1, 3, 10.0, 10.0).hold
    assert core.decide(np.full(138, np.nan), 1, 4, 10.0, 10.0).hold
    nan_core = AgentCore(Fixed([np.nan, 0, 0, 0]))
    assert nan_core.decide(obs, 1, 1, 0.0, 0.0).reason.startswith("bad action")
    assert core.sent == 2 and sum(core.held.values()) == 4 and nan_core.sent == 0
    assert core.space_mismatch("none", 10).startswith("the policy was trained on 'sens'")
    assert core.space_mismatch("sens", 138) is None
