"""The arm's kinematics alone (kuka_sim.kinematics) and joint-position steps of the Kuka cell."""
from __future__ import annotations

import numpy as np
import pytest

from kuka_sim.cell import InvalidCommand
from kuka_sim.config import CellConfig
from kuka_sim.kinematics import COMMANDED_JOINTS, ArmModel
from kuka_sim.worlds import make_cell

SHIFT = np.array([0.04, -0.03, -0.05, 0.2])


def _cell(grasp_point="fingers", seed=5):
    cell = make_cell(CellConfig(task="reach", layout="free", grasp_point=grasp_point, max_steps=50))
    cell.reset(seed=seed)
    return cell


@pytest.mark.parametrize("grasp_point", ["fingers", "link"])
def test_the_arm_model_set_from_joint_states_has_the_cells_grasp_point(grasp_point):
    cell, model = _cell(grasp_point), ArmModel(grasp_point)
    try:
        for _ in range(2):
            names, pos, _ = cell.joint_state()
            model.set_joints(names, pos)
            np.testing.assert_allclose(model.grasp(), cell.grasp_point(), atol=1e-9)
            cell.step(SHIFT)
    finally:
        cell.close()
        model.close()


def test_a_joint_step_to_the_models_ik_of_a_shift_moves_the_arm_as_the_shift_does():
    by_shift, by_joints, model = _cell(), _cell(), ArmModel()
    try:
        for _ in range(3):
            names, pos, _ = by_joints.joint_state()
            model.set_joints(names, pos)
            yaw = model.joints()[7] - SHIFT[3]  # +dyaw about world z is -dyaw about the joint (kuka.py)
            q = model.ik(model.grasp() + SHIFT[:3], yaw)
            a = by_shift.step(SHIFT)
            b = by_joints.step_joints(COMMANDED_JOINTS, [*q, yaw])
            np.testing.assert_allclose(by_joints.grasp_point(), by_shift.grasp_point(), atol=1e-6)
            assert (a.step, a.status) == (b.step, b.status) and a.reward == pytest.approx(b.reward, abs=1e-6)
    finally:
        for x in (by_shift, by_joints, model):
            x.close()


@pytest.mark.parametrize("names, positions, why", [
    (["J0"], [float("nan")], "non-finite"),
    (["J0", "J9"], [0.0, 0.0], "are not the arm's"),
    (["J1"], [2.5], "past its limit"),
    (["J0", "J0"], [0.0, 0.0], "each once"),
    (["J0", "J1"], [0.0], "2 joint names for 1 positions"),
    (["base_left_finger_joint"], [0.1], "are not the arm's"),
])
def test_a_bad_joint_command_is_refused_and_changes_nothing(names, positions, why):
    cell = _cell()
    try:
        before = (cell.step_index, cell.grasp_point())
        with pytest.raises(InvalidCommand, match=why):
            cell.step_joints(names, positions)
        assert cell.step_index == before[0] and np.array_equal(cell.grasp_point(), before[1])
    finally:
        cell.close()


def test_the_reacher_takes_no_joint_positions():
    cell = make_cell(CellConfig(world="reacher", task="reach", layout="free", observation_space="none"))
    cell.reset(seed=1)
    try:
        with pytest.raises(InvalidCommand, match="takes no joint positions"):
            cell.step_joints(["J0"], [0.0])
    finally:
        cell.close()
