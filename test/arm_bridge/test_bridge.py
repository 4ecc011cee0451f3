"""The arm bridge's rules alone (arm_bridge.bridge, no rclpy): every limit holds, and a refusal moves nothing."""
from __future__ import annotations

import math

import numpy as np
import pytest

from arm_bridge.bridge import BridgeCore, Dropped, Refused
from arm_bridge.config import BridgeConfig
from cell_base.params import SettingsError
from kuka_sim.arm_limits import GRIPPER_RANGE
from kuka_sim.config import CellConfig
from kuka_sim.kinematics import JOINT_LIMIT, ArmModel
from kuka_sim.worlds import make_cell


@pytest.fixture(scope="module")
def joints():
    with make_cell(CellConfig(task="reach", layout="free")) as cell:
        cell.reset(seed=3)
        names, pos, _ = cell.joint_state()
        return list(names), pos.copy(), cell.grasp_point().copy()


def _core(joints, **cfg):
    core = BridgeCore(BridgeConfig(**cfg), ArmModel())
    core.joint_states(joints[0], joints[1], 0.0, 0.0)
    return core


def _in_box(core, point):
    lo, hi = (np.array(b) for b in core.config.box)
    return bool(np.all(point >= lo - 1e-9) and np.all(point <= hi + 1e-9))


def test_no_command_before_joint_states_and_none_that_is_not_finite(joints):
    core = BridgeCore(BridgeConfig(), ArmModel())
    assert isinstance(core.command([0.01, 0, 0, 0], 0.0, 0.0), Refused)
    core.joint_states(joints[0], joints[1], 0.0, 0.0)
    for bad in ([math.nan, 0, 0, 0], [0, math.inf, 0, 0], [0, 0, 0], "shift"):
        out = core.command(bad, 0.0, 0.0)
        assert isinstance(out, Refused), bad
    assert (core.refused, core.sent) == (5, 0)


@pytest.mark.parametrize("shift", [[1e300, -1e300, 1e300, 1e300], [0.0, 0.0, -5.0, 0.0], [2.0, 2.0, 2.0, -40.0]])
def test_a_huge_or_outside_shift_is_sent_inside_the_box_and_under_every_speed_limit(joints, shift):
    core = _core(joints)
    m = core.command(shift, 0.0, 0.0)
    assert not isinstance(m, Refused) and m.limited
    v = np.array(m.linear)
    assert np.linalg.norm(v) <= core.config.max_speed + 1e-9
    assert abs(m.yaw_rate) <= core.config.max_yaw_rate + 1e-9
    assert _in_box(core, joints[2] + v * core.config.period)


def test_a_target_outside_the_workspace_stops_at_its_face(joints):
    core = _core(joints, max_speed=2.0)
    m = core.command([0.0, 0.0, -1.0, 0.0], 0.0, 0.0)
    z = joints[2][2] + m.linear[2] * core.config.period
    assert z == pytest.approx(core.config.workspace_z_min) and "workspace" in m.limited


def test_a_small_shift_inside_the_box_is_sent_as_it_is(joints):
    core = _core(joints)
    m = core.command([0.01, -0.01, 0.005, 0.1], 0.0, 0.0)
    np.testing.assert_allclose(np.array(m.linear) * 0.1, [0.01, -0.01, 0.005], atol=1e-12)
    assert m.yaw_rate == pytest.approx(1.0) and not m.limited


def test_joint_output_keeps_the_joint_limits_and_the_joint_speed(joints):
    core = _core(joints, output="trajectory", max_joint_speed=0.5, max_speed=2.0)
    m = core.command([0.3, 0.3, -0.3, 3.0], 0.0, 0.0)
    q = np.array(m.positions[:7])
    assert np.all(np.abs(q) <= JOINT_LIMIT)
    assert np.max(np.abs(q - joints[1][:7])) <= 0.5 * core.config.period + 1e-9 and "joint speed" in m.limited
    assert m.duration == core.config.period and len(m.positions) == 8


def test_a_silent_agent_gets_zero_motion_once_per_silence(joints):
    core = _core(joints, command_timeout=0.25)
    core.joint_states(joints[0], joints[1], 10.0, 10.0)
    assert core.tick(10.0, 10.0) == (None, "")  # nothing was ever sent: nothing to stop
    core.command([0.01, 0, 0, 0], 10.0, 10.0)
    assert core.tick(10.2, 10.2)[0] is None
    zero, why = core.tick(10.26, 10.26)
    assert zero is not None and zero.zero and zero.linear == (0.0, 0.0, 0.0) and "no shift" in why
    assert core.tick(10.3, 10.3)[0] is None
    core.joint_states(joints[0], joints[1], 12.0, 12.0)
    core.command([0.01, 0, 0, 0], 12.0, 12.0)
    assert core.tick(12.3, 12.3)[0].zero


@pytest.mark.parametrize("stamp, arrival, why", [(-100.0, 0.0, "stale joint_states: stamped 100.00 s before"),
                                                 (1e6, 0.0, "ahead of the node's clock"),
                                                 (0.0, -1.5, "no joint_states for 1.50 s")])
def test_stale_or_missing_joint_states_hold_the_arm_once_and_fresh_ones_resume(joints, stamp, arrival, why):
    core = _core(joints, output="trajectory")
    sent = core.command([0.01, 0, 0, 0], 0.0, 0.0)
    assert not isinstance(sent, Refused)
    core.joint_states(joints[0], joints[1] + 0.05, stamp, arrival)  # the arm's state as it last came
    out = core.command([0.01, 0, 0, 0], 0.0, 0.0)
    assert isinstance(out, Refused) and why in out, out
    hold, reason = core.tick(0.0, 0.0)
    assert hold.zero and why in reason
    assert hold.positions == sent.positions  # the target the controller holds, not the state no longer known
    assert core.tick(0.1, 0.1) == (None, "")  # once
    for _ in range(10):
        assert isinstance(core.command([0.01, 0, 0, 0], 0.0, 0.0), Refused)
    core.joint_states(joints[0], joints[1], 5.0, 5.0)
    assert not isinstance(core.command([0.01, 0, 0, 0], 5.0, 5.0), Refused)
    assert (core.sent, core.refused) == (2, 11)


def test_a_shift_older_than_the_newest_sent_is_dropped_and_a_new_timeline_starts_afresh(joints):
    core = _core(joints)
    stamp = (7, 0)
    sent = [step for step in (10, 5, 11, 3, 12, 12, 1)
            if not isinstance(core.command([0.01, 0, 0, 0], 0.0, 0.0, (stamp, step)), Refused)]
    assert sent == [10, 11, 12] and core.dropped == 4 and core.refused == 0
    late = core.command([0.01, 0, 0, 0], 0.0, 0.0, ((6, 500_000_000), 20))  # 0.5 s behind: a late message
    assert isinstance(late, Dropped) and "out of order" in late
    assert not isinstance(core.command([0.01, 0, 0, 0], 0.0, 0.0, ((0, 0), 1)), Refused)  # 7 s back: restarted
    assert core.timelines == 2
    for _ in range(3):  # no order at all (stamp and step 0): every one is sent
        assert not isinstance(core.command([0.01, 0, 0, 0], 0.0, 0.0), Refused)


def test_the_gripper_turns_no_further_than_its_range(joints):
    core = _core(joints, output="trajectory")
    for _ in range(100):
        m = core.command([0.0, 0.0, 0.0, 0.3], 0.0, 0.0)
        core.model.set_joints(core.joint_names, m.positions)
    assert abs(m.positions[7]) == pytest.approx(GRIPPER_RANGE) and "gripper range" in m.limited


def test_the_emergency_stop_holds_until_released(joints):
    core = _core(joints, output="trajectory")
    zero = core.set_estop(True)
    assert zero.zero and np.allclose(zero.positions[:7], joints[1][:7])
    assert core.set_estop(True) is None  # held already: no second stop
    assert isinstance(core.command([0.01, 0, 0, 0], 0.0, 0.0), Refused)
    assert core.set_estop(False) is None
    assert not isinstance(core.command([0.01, 0, 0, 0], 0.0, 0.0), Refused)


@pytest.mark.parametrize("bad, why", [({"period": 0.0}, "period"), ({"max_speed": math.nan}, "max_speed"),
                                      ({"workspace_x_min": 0.8}, "must be below"), ({"output": "torque"}, "output")])
def test_bad_settings_are_refused_in_one_line(bad, why):
    with pytest.raises(SettingsError, match=why):
        BridgeConfig(**bad)
