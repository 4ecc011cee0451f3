"""The simulated worlds: check_env, seed determinism, scripted success/failure paths, bad shifts."""
from __future__ import annotations

import hashlib
import warnings

import gymnasium as gym
import numpy as np
import pytest

from kuka_sim import envs
from kuka_sim.cell import InvalidCommand
from kuka_sim.config import CellConfig
from kuka_sim.kuka import BLOCK, WORKSPACE
from kuka_sim.worlds import make_cell


def drive_to(cell, target_fn, steps=30, approach_from_above=True, key="grasp", turn=None, history=None):
    """A hand-written controller: move the grasp point (or the held block) to target_fn(); from above, Pick also
    turns the fingers to open across a diagonal first (rl_agent.scripted.approach, the scripted baseline's rule;
    ``turn=False``: it keeps the yaw). ``history`` (a list, Kuka): each step appends (the tower's displacement
    before it, its StepResult)."""
    from rl_agent.scripted import approach
    result = cell.last
    for _ in range(steps):
        here = cell.grasp_point() if key == "grasp" else np.array(
            cell.client.getBasePositionAndOrientation(cell.blocks[cell.goal_block])[0])
        if approach_from_above:
            turn = key == "grasp" and cell.config.task == "pick" if turn is None else turn
            d = approach(target_fn(), here, yaw=cell.gripper_pose()[2] if turn else None)
        else:
            d = np.append(target_fn() - here, 0.0)
        before = cell.tower_displacement() if history is not None else None
        result = cell.step(np.clip(d, (-0.1, -0.1, -0.1, -0.5), (0.1, 0.1, 0.1, 0.5)))
        if history is not None:
            history.append((before, result))
        if result.terminated or result.truncated:
            break
    return result


@pytest.mark.parametrize("env_id", ["kuka_cell/Pick-sens-v0", "kuka_cell/Place-sens_no_gr-v0",
                                    "kuka_cell/Pick-all-v0", "kuka_cell/Pick-images-v0",
                                    "kuka_cell/Reach-none-v0", "kuka_cell/Reach-all-v0",
                                    "kuka_cell/Reacher-images-v0", "kuka_cell/Reacher-none-v0"])
def test_check_env(env_id):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id).unwrapped
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            check_env(env, skip_render_check=True)
            sb3_check_env(env, warn=False)
    finally:
        env.close()


def test_the_registered_time_limit_and_the_cell_end_an_episode_on_the_same_step():
    """spec.max_episode_steps is the cell's own limit (max_steps - 1 actions): gymnasium's TimeLimit and the cell
    truncate together, with is_success (and with max_steps=N, max_episode_steps=N - 1); a render mode the cell
    does not offer is refused with what to do instead."""
    env = gym.make("kuka_cell/Reacher-none-v0", reach_terminate=False)  # (it would stop at the goal)
    assert env.spec.max_episode_steps == env.unwrapped.config.max_steps - 1
    env.reset(seed=3)
    steps, truncated = 0, False
    while not truncated:
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        steps += 1
        assert not terminated
    assert steps == env.spec.max_episode_steps and info["status"] == "truncated" and "is_success" in info
    env.close()
    longer = gym.make("kuka_cell/Reacher-none-v0", reach_terminate=False, max_steps=60, max_episode_steps=59)
    longer.reset(seed=3)
    for k in range(1, 60):
        _, _, _, truncated, info = longer.step(longer.action_space.sample())
        assert truncated == (k == 59) and (info.get("status") == "truncated") == (k == 59), k
    longer.close()
    with pytest.raises(ValueError, match="rgb_array"):  # (gymnasium.make wraps rgb_array in HumanRendering)
        envs.CellEnv(render_mode="human", world="reacher", task="reach", layout="free", observation_space="none")


def _digest(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    h = hashlib.sha256(obs.tobytes())
    for a in actions:
        obs, r, *_ = env.step(a)
        h.update(obs.tobytes())
        h.update(np.float64(r).tobytes())
    return h.hexdigest()


def _episode_digest(cell, seed, scripted, **overrides):
    """Features of every block, rewards and both images of one Kuka episode: scripted (grasps) or random shifts."""
    from rl_agent.scripted import ScriptedPolicy
    cell.reset(seed=seed, **overrides)
    policy, rng, h = ScriptedPolicy(cell.config.task), np.random.default_rng(seed), hashlib.sha256()
    for _ in range(25):
        shift = policy.shift(cell.features("none")) if scripted else rng.uniform(-1, 1, 4) * (0.1, 0.1, 0.1, 0.5)
        result = cell.step(shift)
        for part in (cell.features("all"), np.float64(result.reward), cell.stacked_images()):
            h.update(np.ascontiguousarray(part).tobytes())
        if result.terminated or result.truncated:
            break
    return h.hexdigest(), result.status


def test_an_episode_is_the_same_in_a_rebuilt_world_and_in_a_kept_one_after_grasps_and_releases():
    """The table, floor and arm stay loaded between episodes (KukaCell._clear_world): an episode must still be the
    one a world built from scratch gives, bit for bit, after episodes that grasped (collision filters, constraints),
    placed and released, toppled towers, and after a change of the arm's visual meshes."""
    kept = make_cell(CellConfig(task="pick"))
    history = [(dict(task="pick", layout="tower", tower_height=3), True), (dict(task="place", layout="absolute",
               tower_height=2), True), (dict(task="pick", layout="row", tower_height=3), False),
               (dict(task="pick", layout="tower", tower_height=3, render_mesh="full"), True)]
    try:
        for k, (overrides, scripted) in enumerate(history):
            _episode_digest(kept, 50 + k, scripted, **overrides)
        for overrides, scripted, seed in ((dict(task="pick", layout="tower", tower_height=3, render_mesh="lowpoly"),
                                           True, 50), (dict(task="pick", layout="row", tower_height=2), False, 3),
                                          (dict(task="place", layout="absolute", tower_height=2), True, 51)):
            fresh = make_cell(CellConfig(**overrides))
            fresh.reuse_static_world = False  # resetSimulation and load everything, as before the world was kept
            try:
                want = _episode_digest(fresh, seed, scripted)
            finally:
                fresh.close()
            got = _episode_digest(kept, seed, scripted, **overrides)
            assert got == want, f"{overrides}, seed {seed}: a kept world gave another episode than a rebuilt one"
        assert want[1] == "success"  # the place episode released its block on the tower
    finally:
        kept.close()


@pytest.mark.parametrize("env_id", ["kuka_cell/Pick-images-v0", "kuka_cell/Place-images-v0",
                                    "kuka_cell/Reach-images-v0", "kuka_cell/Reacher-images-v0"])
def test_same_seed_same_images(env_id):
    env = gym.make(env_id).unwrapped
    other = gym.make(env_id).unwrapped  # a second cell in the same process
    actions = np.random.default_rng(0).uniform(-1, 1, (4, env.action_space.shape[0]))
    try:
        a = _digest(env, 7, actions)
        assert _digest(other, 7, actions) == a  # another cell, same seed
        _digest(env, 8, actions)
        assert _digest(env, 7, actions) == a  # after other episodes
        assert _digest(env, 8, actions) != a
    finally:
        env.close()
        other.close()


def _tips_midpoint(cell):
    tips = [cell.client.getLinkState(cell.arm, t, computeForwardKinematics=True)[4] for t in (10, 13)]
    return np.mean(np.array(tips)[:, :2], axis=0)


def test_the_link_grasp_point_is_off_the_fingers_and_the_fingers_one_is_between_them_at_any_yaw():
    from kuka_sim.kinematics import FINGER_CENTRE
    link = make_cell(CellConfig(task="pick", grasp_point="link"))
    fingers = make_cell(CellConfig(task="pick", grasp_point="fingers"))
    try:
        link.reset(seed=3)
        off = _tips_midpoint(link) - link.grasp_point()[:2]
        np.testing.assert_allclose(off, FINGER_CENTRE, atol=1e-3)  # at the reset yaw the fingers sit 2.4 cm to +y
        fingers.reset(seed=3)
        np.testing.assert_allclose(fingers.grasp_point(), (0.45, 0.0, 0.35), atol=5e-3)  # the start is the start
        for shift in ([0, 0, 0, 0.5], [0.03, -0.02, -0.05, 0.0], [0, 0, 0, -1.5], [-0.04, 0.05, 0.02, 0.0],
                      [0, 0, 0, 2.5], [0.02, 0.02, -0.03, 0.0]):
            before = fingers.grasp_point()
            fingers.step(shift)
            here = fingers.grasp_point()
            np.testing.assert_allclose(here[:2], _tips_midpoint(fingers), atol=1e-9)
            # inverse kinematics aims the link so that the point between the fingers lands on the target
            np.testing.assert_allclose(here, before + shift[:3], atol=6e-3)
    finally:
        link.close()
        fingers.close()


def test_pick_succeeds_from_above_with_the_fingers_grasp_point():
    """Centred fingers open across x at the reset yaw: a tower on the +-x side is in their way there; turned to open
    across a diagonal (drive_to, rl_agent.scripted.DIAGONAL_YAW) they clear a tower on any side."""
    cell = make_cell(CellConfig(task="pick", tower_height=3, grasp_point="fingers"))
    try:
        sides, straight = set(), []
        for seed in range(10):
            goal = lambda: cell.block_poses()[0][cell.goal_block]  # noqa: E731
            cell.reset(seed=seed)
            sides |= set(cell.tower_sides)
            assert drive_to(cell, goal).status == "success", f"seed {seed}: {cell.last.reason}"
            if cell.tower_sides[0] == "+x":  # the same start without the turn fails
                cell.reset(seed=seed)
                straight.append(drive_to(cell, goal, turn=False).status)
        assert sides == {"+x", "-x", "+y", "-y"}
        assert straight and "success" not in straight, straight
    finally:
        cell.close()


def _pick_with_scripted_yaw(cell, seed, turn):
    """One Pick episode of drive_to toward the goal block; (result, tower displacement when the fingers began to
    close)."""
    cell.reset(seed=seed)
    goal, history = cell.block_poses()[0][cell.goal_block], []
    result = drive_to(cell, lambda: goal, turn=turn, history=history)
    return result, next((before for before, r in history if r.info.get("grasped")), None)


def test_the_open_hand_on_a_diagonal_topples_an_adjacent_tower_on_the_way_down_and_parallel_to_it_does_not():
    """Why Pick's block displacement is large for every policy here. The open hand is far wider than the 4 mm
    between the goal block and the tower (the finger bases flare out): coming down across a diagonal (the
    scripted baseline's yaw, the one that reaches the goal block with a tower on any side), a finger base lands
    on the tower and topples it before the fingers close; fingers that open along the tower's face (across x,
    with the tower on +-y) pass beside it. Both grasps succeed. With the tower 3 cm away (tower_gap) the
    diagonal hand mostly clears it."""
    moved = {"diagonal": [], "parallel": [], "diagonal, 3 cm": []}
    with make_cell(CellConfig(task="pick", tower_height=3, grasp_point="fingers")) as cell:
        for seed in range(12):
            cell.reset(seed=seed)
            if cell.tower_sides[0] not in ("+y", "-y"):
                continue
            for kind, turn in (("diagonal", True), ("parallel", False)):
                result, before_grasp = _pick_with_scripted_yaw(cell, seed, turn)
                assert result.status == "success", (kind, seed, result.reason)
                moved[kind].append((before_grasp, result.info["block_displacement"]))
    with make_cell(CellConfig(task="pick", tower_height=3, grasp_point="fingers", tower_gap=0.03)) as cell:
        for seed in range(12):
            result, before_grasp = _pick_with_scripted_yaw(cell, seed, True)
            assert result.status == "success", (seed, result.reason)
            moved["diagonal, 3 cm"].append((before_grasp, result.info["block_displacement"]))
    assert len(moved["parallel"]) >= 3
    assert max(d for _, d in moved["parallel"]) < 0.01, moved
    assert min(b for b, _ in moved["diagonal"]) > 0.1, moved  # toppled before the fingers closed
    far = sorted(d for _, d in moved["diagonal, 3 cm"])
    assert far[len(far) // 2] < 0.1 < min(d for _, d in moved["diagonal"]), moved


def test_the_tower_stands_tower_gap_from_the_goal_block():
    for gap in (0.004, 0.03):
        with make_cell(CellConfig(task="pick", layout="row", tower_height=2, tower_gap=gap)) as cell:
            cell.reset(seed=3)
            pos = cell.block_poses()[0]
            centre = pos[cell.goal_block][:2]
            bottoms = [pos[i][:2] for i in cell.tower if pos[i][2] < BLOCK]
            assert len(bottoms) == 2
            for b in bottoms:
                assert np.linalg.norm(b - centre) == pytest.approx(BLOCK + gap, abs=1e-3)
    for bad in (-0.01, 0.5, float("nan")):
        with pytest.raises(ValueError, match="tower_gap"):
            CellConfig(task="pick", tower_gap=bad)


def test_pick_success_path():
    with make_cell(CellConfig(task="pick", tower_height=3)) as cell:
        cell.reset(seed=1)
        result = drive_to(cell, cell.goal_position)
        assert result.status == "success", result.reason
        assert result.terminated and not result.truncated
        assert result.reward > 45  # +50 minus the residual distance term
        assert cell.last.info["grasped"]


def test_pick_failure_when_goal_block_pushed_away():
    with make_cell(CellConfig(task="pick", tower_height=1)) as cell:
        for seed in range(50):  # a layout whose tower stands on a y side, so an x sweep hits only the goal block
            cell.reset(seed=seed)
            offset = cell.block_poses()[0][cell.tower[0]] - cell.goal_position()
            if abs(offset[1]) > abs(offset[0]):
                break
        goal = cell.goal_position()
        beside = goal + np.array([-0.15, 0.0, 0.03])  # above grasp tolerance; the fingers open along x, one leads
        drive_to(cell, lambda: beside, turn=False)
        result = cell.last
        for _ in range(8):
            if result.terminated:
                break
            result = cell.step([0.05, 0.0, 0.0, 0.0])
        assert result.status == "failure", (result.status, result.reason)
        assert "pushed" in result.reason and result.reward < 0


@pytest.mark.parametrize("layout,height", [("absolute", 4), ("relative", 1), ("relative", 9)])
def test_place_success_path(layout, height):
    with make_cell(CellConfig(task="place", layout=layout, tower_height=height)) as cell:
        cell.reset(seed=3)
        result = drive_to(cell, cell.goal_position, key="held")
        assert result.status == "success", result.reason
        assert result.info["block_displacement"] < BLOCK / 2


def test_place_failure_when_tower_toppled():
    with make_cell(CellConfig(task="place", layout="absolute", tower_height=5)) as cell:
        cell.reset(seed=4)
        goal = cell.goal_position()
        beside = goal + np.array([0.0, -0.15, -0.12])  # held block level with the upper tower blocks
        drive_to(cell, lambda: beside, key="held")
        result = cell.last
        for _ in range(6):
            if result.terminated:
                break
            result = cell.step([0.0, 0.1, 0.0, 0.0])
        assert result.status == "failure" and "toppled" in result.reason, result.reason
        assert result.info["block_displacement"] > BLOCK


def test_truncation_is_not_termination():
    with make_cell(CellConfig(task="pick", max_steps=3)) as cell:
        cell.reset(seed=0)
        r1 = cell.step([0, 0, 0.01, 0])
        r2 = cell.step([0, 0, 0.01, 0])
        assert not r1.truncated and r2.truncated and not r2.terminated and r2.status == "truncated"
        with pytest.raises(RuntimeError):
            cell.step([0, 0, 0, 0])


@pytest.mark.parametrize("bad", [[np.nan, 0, 0, 0], [0, np.inf, 0, 0], [0, 0, 0], "abc", [0, 0, 0, 0, 0]])
def test_bad_shift_is_rejected_and_changes_nothing(bad):
    with make_cell(CellConfig()) as cell:
        cell.reset(seed=5)
        before = (cell.grasp_point().copy(), cell.block_poses()[0].copy(), cell.step_index, cell.sim_time)
        with pytest.raises(InvalidCommand):
            cell.step(bad)
        after = (cell.grasp_point(), cell.block_poses()[0], cell.step_index, cell.sim_time)
        np.testing.assert_array_equal(before[0], after[0])
        np.testing.assert_array_equal(before[1], after[1])
        assert before[2:] == after[2:]


def test_huge_shift_is_clipped_to_the_workspace():
    with make_cell(CellConfig()) as cell:
        cell.reset(seed=6)
        for shift in ([1e300, -1e300, 1e300, 1e300], [-1e308, 1e308, -1e308, -1e308]):
            result = cell.step(shift)
            grip = cell.grasp_point()
            assert np.all(np.isfinite(grip)) and np.isfinite(result.reward)
            assert np.all(grip >= WORKSPACE[0] - 0.05) and np.all(grip <= WORKSPACE[1] + 0.05)
            assert -np.pi <= cell.robot.target_yaw <= np.pi
            assert np.all(np.isfinite(cell.features()))


def test_goal_images_do_not_disturb_the_episode():
    with make_cell(CellConfig(task="place", layout="relative")) as cell:
        cell.reset(seed=8)
        before = cell.images()["camera_xz"].copy(), cell.block_poses()[0].copy()
        goal = cell.goal_images()
        assert goal["camera_xz"].dtype == np.uint8 and goal["camera_xz"].shape == (128, 128, 3)
        cell.touch()  # force a fresh render
        np.testing.assert_array_equal(cell.images()["camera_xz"], before[0])
        np.testing.assert_array_equal(cell.block_poses()[0], before[1])
        assert not np.array_equal(goal["camera_xz"], before[0])


def test_reacher_reaches_its_goal_and_rejects_bad_shifts():
    from kuka_sim.reacher import wrap
    with make_cell(CellConfig(world="reacher", task="reach", layout="free", observation_space="images")) as cell:
        cell.reset(seed=9)
        assert cell.stacked_images().shape == (128, 128, 3)
        with pytest.raises(InvalidCommand):
            cell.step([np.nan, 0.0])
        d = np.array([wrap(cell.q_goal[0] - cell.q[0]), cell.q_goal[1] - cell.q[1]])
        result = cell.step(d)
        assert result.status == "success" and result.reward > 49


def test_bad_config_is_refused_with_a_reason():
    for bad, word in [({"tower_height": 10}, "tower_height"), ({"task": "place", "layout": "row"}, "layout"),
                      ({"observation_space": "pixels"}, "observation_space"), ({"lam": float("nan")}, "lam")]:
        with pytest.raises(ValueError, match=word):
            CellConfig(**bad)


def test_a_block_knocked_off_the_table_rests_on_the_floor():
    """No block falls forever: the step after it left the table settles before the substep cap."""
    from kuka_sim.config import CellConfig
    from kuka_sim.kuka import FLOOR_Z
    from kuka_sim.worlds import make_cell
    with make_cell(CellConfig(task="pick", tower_height=2)) as cell:
        cell.reset(seed=1)
        uid = cell.blocks[cell.tower[-1]]
        cell.client.resetBasePositionAndOrientation(uid, (1.6, 0.0, 0.3), (0, 0, 0, 1))  # beyond the table's edge
        cell.touch()
        cell.step([0.0, 0.0, 0.0, 0.0])
        r = cell.step([0.0, 0.0, 0.0, 0.0])
        z = cell.block_poses()[0][cell.tower[-1]][2]
        assert abs(z - (FLOOR_Z + 0.025)) < 0.01, z
        assert r.info["substeps"] < cell.config.substeps_max
        assert np.isfinite(r.reward)


def test_reset_options_may_not_change_the_observation_space():
    env = gym.make("kuka_cell/Pick-all-v0", tower_height=3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="would change the observation space"):
        env.reset(seed=1, options={"tower_height": 4})  # `all` grows with the blocks
    with pytest.raises(ValueError, match="would change the observation space"):
        env.reset(seed=1, options={"observation_space": "none"})
    env.close()
    env = gym.make("kuka_cell/Pick-sens-v0", tower_height=3)
    obs, _ = env.reset(seed=1, options={"tower_height": 5})  # sens keeps its size: allowed
    assert obs.shape == env.observation_space.shape and env.unwrapped.config.tower_height == 5
    env.close()


def test_reacher_hand_crafted_baseline_is_eq_4_1_and_truncation_gives_no_penalty():
    from kuka_sim.reacher import state_distance, wrap
    with make_cell(CellConfig(world="reacher", task="reach", layout="free", observation_space="none",
                              reacher_reward="distance", max_steps=3)) as cell:
        cell.reset(seed=4)
        r = cell.step([0.1, -0.2])
        assert r.reward == pytest.approx(-state_distance(cell.q, cell.q_goal))
        assert r.reward == pytest.approx(-np.hypot(wrap(cell.q[0] - cell.q_goal[0]), cell.q[1] - cell.q_goal[1]))
        cell.reset(seed=4)
        cell.step([0.0, 0.0])
        last = cell.step([0.0, 0.0])
        assert last.truncated and last.reward == pytest.approx(-state_distance(cell.q, cell.q_goal))  # no C
    assert state_distance([np.pi - 0.1, 0.0], [-np.pi + 0.1, 0.0]) == pytest.approx(0.2)  # the base angle wraps
    with pytest.raises(ValueError, match="reacher_reward"):
        CellConfig(reacher_reward="other")


def test_reacher_thesis_bounds_stop_the_bottom_joint_and_keep_the_fingertip_off_the_centre():
    """``reacher_bounds=thesis``: the bottom joint stops at +-180 degrees instead of wrapping, the elbow at +-90
    (the fingertip never nearer the centre than 0.149 m), and the state distance does not wrap; ``open`` wraps
    and lets the fingertip pass within 2 cm of the centre."""
    from kuka_sim.reacher import fingertip, state_distance
    def run(bounds: str) -> tuple[np.ndarray, float, dict]:
        with make_cell(CellConfig(world="reacher", task="reach", layout="free", observation_space="none",
                                  goal="fixed", reach_distance=160.0, reacher_bounds=bounds,
                                  reacher_reward="distance")) as cell:
            cell.reset(seed=3)
            nearest = 1.0
            for _ in range(5):
                r = cell.step([1.0, 1.0])
                nearest = min(nearest, float(np.linalg.norm(fingertip(cell.q))))
            return cell.q.copy(), nearest, r

    q, nearest, r = run("thesis")
    assert q == pytest.approx([np.pi, np.pi / 2]) and nearest == pytest.approx(0.1487, abs=1e-4)
    assert r.reward == pytest.approx(-np.hypot(np.pi, np.pi / 2 - 1.0))  # the long way back: no wrap
    q, nearest, _ = run("open")
    assert -np.pi <= q[0] < np.pi and q[0] != pytest.approx(np.pi) and q[1] == 3.0 and nearest < 0.02
    assert state_distance([np.pi - 0.1, 0.0], [-np.pi + 0.1, 0.0], base_wraps=False) == pytest.approx(2 * np.pi - 0.2)


def test_reacher_thesis_bounds_start_on_the_side_the_stops_allow():
    """A start d degrees from a goal near a stop turns the other way rather than through the stop."""
    with make_cell(CellConfig(world="reacher", task="reach", layout="free", observation_space="none",
                              goal="random", reach_distance=170.0, reacher_bounds="thesis")) as cell:
        for seed in range(12):
            info = cell.reset(seed=seed).info
            assert -np.pi <= info["q"][0] <= np.pi and abs(info["q_goal"][1]) <= np.pi / 2
            assert abs(info["q"][0] - info["q_goal"][0]) == pytest.approx(np.radians(170.0))


@pytest.mark.parametrize("degrees", [30, 100, 160])
def test_reacher_across_stop_start_has_the_stop_on_its_direct_path(degrees):
    """``reacher_start=across_stop``: the start is d degrees past the stop nearer the goal, so the direct turn of
    d degrees runs through the stop and the legal one is 360 - d; the goal at ``reacher_goal_base``. A random
    goal is drawn within d degrees of a stop; an arm stepped toward the goal the short way stops at the stop."""
    from kuka_sim.reacher import state_distance, wrap
    turn = np.radians(degrees)
    with make_cell(CellConfig(world="reacher", task="reach", layout="free", observation_space="none",
                              goal="fixed", reacher_goal_base=160.0, reach_distance=degrees, reacher_bounds="thesis",
                              reacher_start="across_stop")) as cell:
        for seed in range(4):
            info = cell.reset(seed=seed).info
            assert info["q_goal"][0] == pytest.approx(np.radians(160.0))
            assert info["q"][0] == pytest.approx(np.radians(160.0 + degrees - 360.0))
            assert state_distance(info["q"], info["q_goal"]) == pytest.approx(turn)  # short way, wrapped
            assert info["angle_distance"] == pytest.approx(2 * np.pi - turn)  # the legal way
        for _ in range(int(np.ceil(turn / 0.5))):  # the short way: negative turns from below -180
            cell.step([-0.5, 0.0])
        assert cell.q[0] == pytest.approx(-np.pi)
    with make_cell(CellConfig(world="reacher", task="reach", layout="free", observation_space="none",
                              goal="random", reach_distance=degrees, reacher_bounds="thesis",
                              reacher_start="across_stop")) as cell:
        sides = set()
        for seed in range(12):
            info = cell.reset(seed=seed).info
            g, q = info["q_goal"][0], info["q"][0]
            assert np.pi - turn <= abs(g) <= np.pi and -np.pi <= q <= np.pi and np.sign(q) != np.sign(g)
            assert abs(float(wrap(q - g))) == pytest.approx(turn)
            sides.add(np.sign(g))
        assert sides == {-1.0, 1.0}


def test_reacher_across_stop_is_refused_where_no_stop_can_lie_between():
    base = dict(world="reacher", task="reach", layout="free", observation_space="none", reach_distance=30.0)
    with pytest.raises(ValueError, match=r"\|reacher_goal_base\| \+ reach_distance must exceed 180"):
        CellConfig(**base, goal="fixed", reacher_goal_base=150.0, reacher_bounds="thesis", reacher_start="across_stop")
    with pytest.raises(ValueError, match="needs world reacher, reacher_bounds thesis"):
        CellConfig(**base, goal="fixed", reacher_goal_base=160.0, reacher_start="across_stop")
    with pytest.raises(ValueError, match="reacher_goal_base is the Reacher's"):
        CellConfig(task="reach", layout="free", reacher_goal_base=10.0)
    with pytest.raises(ValueError, match="reacher_goal_base"):
        CellConfig(**base, reacher_goal_base=181.0)


def _finger_axis_angle(cell) -> float:
    from kuka_sim.kinematics import TIPS
    left, right = (np.array(cell.client.getLinkState(cell.arm, t, computeForwardKinematics=True)[4]) for t in TIPS)
    d = right - left
    return float(np.arctan2(d[1], d[0]))


def test_positive_dyaw_turns_the_gripper_counter_clockwise_seen_from_above():
    from kuka_sim.reacher import wrap
    with make_cell(CellConfig(task="pick", tower_height=1)) as cell:
        cell.reset(seed=1)
        a0, y0 = _finger_axis_angle(cell), cell.gripper_pose()[2]
        assert float(wrap(a0 - y0)) == pytest.approx(0.0, abs=0.02)  # the reported yaw follows the fingers
        cell.step([0.0, 0.0, 0.0, 0.3])
        a1, y1 = _finger_axis_angle(cell), cell.gripper_pose()[2]
        assert float(wrap(a1 - a0)) == pytest.approx(0.3, abs=0.02)  # counter-clockwise: the angle grows
        assert float(wrap(y1 - y0)) == pytest.approx(0.3, abs=0.02)
        cell.step([0.0, 0.0, 0.0, 2 * np.pi + 0.1])  # wraps: the short way round, +0.1
        assert float(wrap(cell.gripper_pose()[2] - y1)) == pytest.approx(0.1, abs=0.02)
        cell.step([0.0, 0.0, 0.0, -0.4])
        assert float(wrap(cell.gripper_pose()[2] - y1)) == pytest.approx(-0.3, abs=0.02)


def test_place_relative_starts_lie_on_the_half_sphere_where_the_arm_reaches_it():
    """Documented in kuka.py: on the sphere for short towers; clipped closer for the tallest."""
    def distances(h, seeds):
        with make_cell(CellConfig(task="place", layout="relative", tower_height=h)) as cell:
            out = []
            for s in seeds:
                cell.reset(seed=s)
                out.append(np.linalg.norm(cell.block_poses()[0][cell.goal_block] - cell.goal_position()))
            return np.array(out)

    short = distances(3, range(8))
    assert np.all(np.abs(short - 0.15) < 0.01), short
    tall = distances(9, range(8))
    assert tall.mean() < 0.13 and np.all(tall <= 0.18), tall  # mostly nearer; tilted fingers up to 2.7 cm farther


def test_low_polygon_visual_meshes_change_the_pictures_little_and_the_physics_not_at_all():
    from kuka_sim.lowpoly import lowpoly_sdf, read_obj
    feats, imgs = {}, {}
    for mesh in ("full", "lowpoly"):
        with make_cell(CellConfig(task="pick", tower_height=2, render_mesh=mesh, image_size=64)) as cell:
            cell.reset(seed=5)
            out = []
            for a in ([0.02, 0.0, -0.05, 0.2], [0.0, 0.03, -0.05, -0.1]):
                cell.step(a)
                out.append(cell.features())
            feats[mesh], imgs[mesh] = out, cell.stacked_images()
    for a, b in zip(feats["full"], feats["lowpoly"]):
        np.testing.assert_array_equal(a, b)  # physics identical
    differ = (imgs["full"] != imgs["lowpoly"]).any(axis=2).mean()
    assert 0 < differ < 0.1, differ  # a coarser surface, the same scene
    import pybullet_data

    sdf = lowpoly_sdf(pybullet_data.getDataPath())
    assert sdf == lowpoly_sdf(pybullet_data.getDataPath())  # cached
    tris = sum(len(read_obj(p)[1]) for p in sdf.parent.glob("link_*.obj"))
    assert tris < 0.06 * 14758, tris  # lowpoly.RATIO of the originals


# blocks moved by hand to where the table hides them wholly or in part from one camera or both: under the top,
# behind its far edges, between the legs
_HIDDEN_SPOTS = ((0.4, 0.3, -0.1), (0.4, 0.6, -0.05), (0.4, 0.55, -0.2), (1.1, 0.0, -0.05), (1.05, 0.2, -0.15),
                 (0.5, -0.52, -0.1), (1.01, 0.0, -0.3))


@pytest.mark.parametrize("world,mesh", [("kuka", "lowpoly"), ("kuka", "full"), ("reacher", "lowpoly")])
def test_static_bodies_drawn_from_a_backdrop_give_the_bytes_of_rasterising_them(world, mesh):
    """kuka_sim.cameras.Backdrop: a cell that draws its static bodies (the Kuka table; the Reacher's floor, walls and
    root) from a backdrop rendered once must give, byte for byte, the images of a cell that rasterises them on every
    frame: goal images, every step of episodes with random shifts, and (Kuka) blocks the table hides wholly or in
    part, where the depth test decides what shows."""
    overrides = (dict(task="pick", render_mesh=mesh) if world == "kuka" else
                 dict(world="reacher", task="reach", layout="free", observation_space="images"))
    cells = {}
    for backdrop in (True, False):
        cells[backdrop] = make_cell(CellConfig(max_steps=40, **overrides))
        cells[backdrop].static_backdrop = backdrop  # read when the cell loads its bodies, at its first reset
    try:
        frames = {}
        for backdrop, cell in cells.items():
            rng, out = np.random.default_rng(3), []
            for seed in (1, 2):
                cell.reset(seed=seed)
                out.append(cell.stacked_images(goal=True))
                for _ in range(6):
                    cell.step(rng.uniform(-1.0, 1.0, cell.action_size) * ([0.03, 0.03, 0.03, 0.3] if world == "kuka"
                                                                          else 0.3))
                    out.append(cell.stacked_images())
            if world == "kuka":
                for spot in _HIDDEN_SPOTS + ((100.0, 100.0, 100.0),):  # the last one: out of sight
                    cell.client.resetBasePositionAndOrientation(cell.blocks[-1], spot, (0.0, 0.0, 0.0, 1.0))
                    cell.touch()
                    out.append(cell.stacked_images())
            frames[backdrop] = out
        for k, (got, want) in enumerate(zip(frames[True], frames[False], strict=True)):
            assert np.array_equal(got, want), f"frame {k}: {int((got != want).any(axis=2).sum())} pixels differ"
        assert len({f.tobytes() for f in frames[False]}) > 10  # the arm moved in the pictures
        if world == "kuka":
            *hidden, away = frames[False][-len(_HIDDEN_SPOTS) - 1:]
            seen = sum(not np.array_equal(h, away) for h in hidden)
            assert 0 < seen < len(hidden), seen  # some spots hide the block wholly, some show a part of it
        # the backdrop cell's own client does not draw its static bodies: the saving is real
        c = cells[True].client
        assert cells[True]._backdrop_on and not cells[False]._backdrop_on
        assert c.getVisualShapeData(0)[0][7][3] == 0.0  # the table; the Reacher's floor
        assert cells[False].client.getVisualShapeData(0)[0][7][3] == 1.0
    finally:
        for cell in cells.values():
            cell.close()


def test_a_collected_dataset_has_the_same_bytes_with_the_backdrop_and_without(tmp_path, monkeypatch):
    """The case that showed a tie in depth must go to the backdrop: ``kuka-cell collect --world kuka --seed 0``,
    episode 12, its last step, where one pixel of a block's edge and the table had the same depth; with '<' for
    the depth test that pixel showed the block, where the renderer, which draws the table first, shows the table."""
    from kuka_sim.cell import CellBase
    from perception_vae.data import collect
    shards = {}
    for backdrop in (True, False):
        monkeypatch.setattr(CellBase, "static_backdrop", backdrop)
        index = collect(tmp_path / str(backdrop), "kuka", episodes=13, steps=20, seed=0, shard_size=1000,
                        progress=False)
        shards[backdrop] = np.load(tmp_path / str(backdrop) / index["shards"][0]["file"])
    for key in ("obs", "next_obs"):
        got, want = shards[True][key], shards[False][key]
        differ = (got != want).reshape(len(got), -1).any(axis=1)
        assert not differ.any(), f"{key}: frames {np.flatnonzero(differ).tolist()} differ"
    assert shards[True]["episode"][-1] == 12


@pytest.mark.parametrize("r", [1, 2, 4])
def test_kuka_reach_starts_r_blocks_from_a_fixed_goal_and_succeeds_there(r):
    cell = make_cell(CellConfig(task="reach", layout="free", observation_space="none", goal="fixed", reach_distance=r))
    try:
        starts = []
        for seed in range(6):
            info = cell.reset(seed=seed).info
            assert np.allclose(info["goal"], (0.55, 0.0, 0.3))
            assert info["start_distance"] <= r * BLOCK + 0.01  # clipping to the workspace only brings it nearer
            starts.append(info["start_distance"])
            towers = cell.block_poses()[0]
            assert len(towers) == 3 and np.all(np.linalg.norm(towers[:, :2] - (0.55, 0.0), axis=1) >= 0.1 - 1e-6)
        assert np.median(starts) == pytest.approx(r * BLOCK, abs=0.01)  # most starts are not clipped
        result = drive_to(cell, cell.goal_position, approach_from_above=False)
        assert result.terminated and result.status == "success", result.reason
        assert result.info["distance"] <= cell.config.reach_tolerance
        assert result.reward == pytest.approx(-result.info["distance"])  # eq. 4.1
    finally:
        cell.close()


def test_kuka_reach_goal_images_show_the_goal_pose_and_random_goals_vary():
    cell = make_cell(CellConfig(task="reach", layout="free", observation_space="images", reach_distance=3))
    try:
        cell.reset(seed=1)
        goal_a = cell.goal_position()
        before = cell.stacked_images().copy()
        goal_img = cell.stacked_images(goal=True)
        assert np.array_equal(cell.stacked_images(), before)  # posing the goal disturbs nothing
        assert np.abs(goal_img.astype(int) - before).mean() > 0.5  # the arm is elsewhere
        drive_to(cell, cell.goal_position, approach_from_above=False)
        assert np.abs(cell.stacked_images().astype(int) - goal_img).mean() < np.abs(before.astype(int) - goal_img).mean()
        cell.reset(seed=2)
        assert np.linalg.norm(cell.goal_position() - goal_a) > 1e-3
    finally:
        cell.close()


@pytest.mark.parametrize("degrees", [30, 100, 160])
def test_reacher_start_differs_from_the_fixed_goal_by_the_bottom_joint_angle(degrees):
    from kuka_sim.reacher import FIXED_GOAL, state_distance
    cell = make_cell(CellConfig(world="reacher", task="reach", layout="free", observation_space="none",
                                goal="fixed", reach_distance=degrees))
    try:
        signs = set()
        for seed in range(8):
            info = cell.reset(seed=seed).info
            assert np.allclose(info["q_goal"], FIXED_GOAL)
            assert info["q"][1] == pytest.approx(FIXED_GOAL[1])
            assert state_distance(info["q"], info["q_goal"]) == pytest.approx(np.radians(degrees))
            signs.add(np.sign(np.sin(info["q"][0] - FIXED_GOAL[0])))
        assert signs == {-1.0, 1.0}
    finally:
        cell.close()


def test_reach_distance_out_of_range_is_refused():
    with pytest.raises(ValueError, match="reach_distance"):
        CellConfig(task="reach", layout="free", reach_distance=11)
    with pytest.raises(ValueError, match="reach_distance: Input should be less than or equal to 180"):
        CellConfig(world="reacher", task="reach", layout="free", observation_space="images", reach_distance=181)
    with pytest.raises(ValueError, match="goal"):
        CellConfig(task="reach", layout="free", goal="sometimes")


def test_the_world_and_task_rules_are_the_cells_and_tasks():
    """kuka_sim.config's WORLD_RULES and TASK_RULES say what the cell and task classes do: the cameras a cell
    renders, whether its arm has a grasp point, which tasks it runs and which of them holds its goal block."""
    from kuka_sim.config import TASK_RULES, WORLD_RULES
    from kuka_sim.tasks import TASKS as TASK_CLASSES
    from kuka_sim.worlds import CELLS

    for world, rules in WORLD_RULES.items():
        assert len(CELLS[world].cameras) == rules.cameras
        assert hasattr(CELLS[world], "gripper_pose") == rules.grasp_point
    assert set(TASK_CLASSES) == set(TASK_RULES)
    for name, rules in TASK_RULES.items():
        assert rules.headline_layout in rules.layouts
        cell = make_cell(CellConfig(task=name, layout=rules.headline_layout, tower_height=rules.headline_height or 1))
        try:
            info = cell.reset(seed=3).info
            assert cell.task.name == name and cell.task.holds_goal_block == rules.holds_goal_block
            assert ("at_goal" in info) == rules.goal_images
        finally:
            cell.close()
