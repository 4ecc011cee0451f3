"""Sensing sphere on hand-placed blocks, observation layouts, eq. 3.8 on known states."""
from __future__ import annotations

import numpy as np
import pytest

from kuka_sim import features as F
from kuka_sim.reward import canonical_quat, displacement, hand_crafted_reward, summarise


def test_sensing_sphere_hand_placed_blocks():
    grip = np.array([0.5, 0.0, 0.3])
    blocks = np.array([
        [0.6, 0.0, 0.3],    # +x, equator, 0.1 m: azimuth 0 -> meridian 0, polar pi/2 -> parallel 4 (of 8)
        [0.5, 0.2, 0.3],    # +y, 0.2 m: azimuth pi/2 -> meridian 4
        [0.5, 0.0, 0.0],    # straight down, 0.3 m: polar pi -> last parallel
        [0.52, 0.0, 0.3],   # nearer block in the same sector as the first: the sector keeps 0.02
        [5.0, 0.0, 0.3],    # beyond r_max: not seen
    ])
    s = F.sensing_sphere(grip, 0.0, blocks, 16, 8, r_max=2.0)
    assert s.shape == (16, 8)
    assert s[0, 4] == pytest.approx(0.02)
    assert s[4, 4] == pytest.approx(0.2)
    assert s[0, 7] == pytest.approx(0.3)  # azimuth of a point straight below is 0 by convention
    expected = np.full((16, 8), 2.0)
    expected[0, 4], expected[4, 4], expected[0, 7] = 0.02, 0.2, 0.3
    np.testing.assert_allclose(s, expected)


def test_sensing_sphere_turns_with_the_gripper():
    grip, block = np.zeros(3), np.array([[0.0, 0.1, 0.0]])  # world +y
    assert F.sensing_sphere(grip, 0.0, block, 4, 2)[1, 1] == pytest.approx(0.1)  # azimuth pi/2 -> meridian 1 of 4
    # gripper yawed by +pi/2: the block now lies on the gripper's +x axis
    assert F.sensing_sphere(grip, np.pi / 2, block, 4, 2)[0, 1] == pytest.approx(0.1)
    assert F.sensing_sphere(grip, 0.0, np.zeros((0, 3)), 4, 2).min() == 2.0
    with pytest.raises(ValueError):
        F.sensing_sphere(grip, 0.0, block, 0, 2)


@pytest.mark.parametrize("space,n,size", [("none", 5, 10), ("all", 5, 45), ("sens", 5, 138), ("sens_no_gr", 9, 131)])
def test_observation_sizes_and_layout(space, n, size):
    rng = np.random.default_rng(0)
    pos, quat = rng.normal(size=(n, 3)), np.tile([0, 0, 0, 1.0], (n, 1))
    obs = F.build_observation(space, [1, 2, 3], [0.5, 0, 0.3], [0, 0, 0, 1], 0.0, pos, quat)
    assert obs.dtype == np.float32 and obs.shape == (size,) == (F.observation_size(space, n),)
    if space in ("none", "all"):
        np.testing.assert_allclose(obs[:3], [1, 2, 3])
    else:
        np.testing.assert_allclose(obs[:3], [0.5, 2, 2.7], rtol=1e-6)  # goal in the gripper frame
    with pytest.raises(ValueError):
        F.build_observation("bogus", [1, 2, 3], [0, 0, 0], [0, 0, 0, 1], 0.0, pos, quat)


def test_reward_eq_3_8_known_states():
    goal, grip = np.array([0.5, 0.0, 0.025]), np.array([0.5, 0.3, 0.425])  # |d|^2 = 0.09 + 0.16 = 0.25
    b0 = np.array([[0.5, 0.05, 0.025, 0, 0, 0, 1.0]])
    b1 = b0 + [[0.1, 0, 0, 0, 0, 0, 0]]
    assert hand_crafted_reward(goal, grip, b0, b0) == pytest.approx(-2.5)
    assert hand_crafted_reward(goal, grip, b1, b0, lam=1 / 16) == pytest.approx(-2.5 - 100 / 16 * 0.01)
    assert hand_crafted_reward(goal, goal, b0, b0, outcome="success") == pytest.approx(50.0)
    assert hand_crafted_reward(goal, goal, b0, b0, outcome="failure") == pytest.approx(-1.0)
    with pytest.raises(ValueError):
        hand_crafted_reward(goal, grip, b0, b0, outcome="maybe")
    np.testing.assert_allclose(canonical_quat([0, 0, 0, -1.0]), [0, 0, 0, 1.0])
    assert displacement([[0, 0, 0], [1, 1, 1]], [[0, 0, 1], [1, 1, 1]]) == pytest.approx(1.0)


def test_eq_3_8_reads_chi_as_the_pose_or_as_the_position_of_a_block():
    goal = grip = np.zeros(3)
    b0 = np.array([[0.5, 0.05, 0.025, 0, 0, 0, 1.0]])
    s = np.sin(np.pi / 4)
    tipped = np.array([[0.5, 0.075, 0.025, s, 0, 0, s]])  # rolled over by 90 degrees, its centre 2.5 cm on
    pose, position = (hand_crafted_reward(goal, grip, tipped, b0, lam=1 / 36, chi=c) for c in ("pose", "position"))
    assert pose == pytest.approx(-100 / 36 * (0.025 ** 2 + 2 - 2 * np.cos(np.pi / 4)))
    assert position == pytest.approx(-100 / 36 * 0.025 ** 2)
    with pytest.raises(ValueError, match="chi"):
        hand_crafted_reward(goal, grip, b0, b0, chi="angle")


def test_a_cells_chi_setting_reaches_its_reward():
    from kuka_sim.config import CellConfig
    from kuka_sim.worlds import make_cell
    rewards = {}
    for chi in ("pose", "position"):
        with make_cell(CellConfig(task="pick", lam=1.0, chi=chi, observation_space="none")) as cell:
            cell.reset(seed=9)
            cell.client.resetBasePositionAndOrientation(cell.blocks[cell.tower[-1]], (0.9, 0.3, 0.025),
                                                        (np.sin(np.pi / 4), 0, 0, np.sin(np.pi / 4)))
            cell.touch()
            rewards[chi] = cell.step([0.0, 0.0, 0.0, 0.0]).reward
    assert rewards["pose"] < rewards["position"] < 0


def test_summary_of_episodes():
    rows = [{"success": True, "trace": 4, "displacement": 0.1}, {"success": False, "trace": 50, "displacement": 0.5}]
    s = summarise(rows)
    assert (s.success_rate, s.mean_trace, s.mean_displacement, s.mean_displacement_success) == (0.5, 27.0, 0.3, 0.1)
    assert np.isnan(summarise(rows[1:]).mean_displacement_success)
