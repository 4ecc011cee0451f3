"""sim_node in an in-process executor over real Fast DDS: reset, shifts, stamps, bad commands, watchdog."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
from helpers import call, reset, send_shift, spin_until, start
from rclpy.parameter import Parameter

from cell_base import convert
from cell_base.ros import contract
from kuka_sim.ros.sim_node import SimNode


def test_reset_then_shifts_all_messages_of_a_step_share_stamp_and_index(ros):
    sim, rec = start(ros)
    resp = reset(ros, rec, use_seed=True, seed=3, tower_height=2)
    assert resp.success and resp.step == 1 and resp.seed == 3
    executor = ros[1]
    n = 4
    for k in range(1, n + 1):
        assert spin_until(executor, lambda k=k: any(s.step == k for s in rec.got["cell_state"]), 10.0), f"no step {k}"
        send_shift(rec, k, [0.02, 0.0, -0.03, 0.05], frame="world")
    assert spin_until(executor, lambda: any(s.step == n + 1 for s in rec.got["cell_state"]), 10.0)
    needed = ["features", "joint_states", "clock"] + [contract.camera_topic(c) for c in rec.cams] + \
             [contract.camera_info_topic(c) for c in rec.cams]
    assert spin_until(executor, lambda: all(len(rec.got[t]) >= n + 1 for t in needed), 10.0), \
        {t: len(rec.got[t]) for t in needed}
    states = {s.step: s for s in rec.got["cell_state"]}
    assert sorted(states) == list(range(1, n + 2))
    stamps = [convert.from_time(states[k].header.stamp) for k in range(1, n + 2)]
    assert all(b > a for a, b in zip(stamps, stamps[1:])), "simulation time must advance every step"

    def stamps_of(topic):
        return {convert.from_time(m.header.stamp if topic != "clock" else m.clock) for m in rec.got[topic]}

    # (a count is not enough: a camera subscriber that joined after a step also gets that step's images again)
    assert spin_until(executor, lambda: all(set(stamps) <= stamps_of(t) for t in needed), 10.0), \
        {t: sorted(set(stamps) - stamps_of(t)) for t in needed}
    feats = {f.step: f for f in rec.got["features"]}
    for k, s in states.items():
        assert feats[k].header.stamp == s.header.stamp and feats[k].space == "sens" and len(feats[k].data) == 138
        assert len(s.block_poses) == 3 and s.tower_height == 2 and s.episode_id == resp.episode_id
    img = rec.got[contract.camera_topic("camera_xz")][-1]
    assert (img.width, img.height, img.encoding) == (128, 128, "rgb8")
    assert convert.image_array(img).shape == (128, 128, 3)
    assert spin_until(executor, lambda: rec.got[contract.goal_image_topic("camera_xz")], 5.0)
    # the observation matches an in-process cell with the same seed and commands
    from kuka_sim.worlds import make_cell
    with make_cell(sim.config) as cell:
        cell.reset(seed=3)
        for _ in range(n):
            cell.step([0.02, 0.0, -0.03, 0.05])
        np.testing.assert_allclose(feats[n + 1].data, cell.features(), rtol=0, atol=0)
        assert bytes(img.data) == cell.images()["camera_xz"].tobytes()


def test_bad_commands_are_counted_and_never_move_the_arm(ros):
    sim, rec = start(ros)
    reset(ros, rec, use_seed=True, seed=4)
    executor = ros[1]
    assert spin_until(executor, lambda: rec.latest() is not None)
    grip0 = sim.cell.grasp_point().copy()
    send_shift(rec, 1, [math.nan, 0, 0, 0])
    send_shift(rec, 1, [0, math.inf, 0, 0])
    send_shift(rec, 7, [0.01, 0, 0, 0])                  # stale/future step index
    send_shift(rec, 1, [0.01, 0, 0, 0], frame="camera")  # wrong frame
    assert spin_until(executor, lambda: sim.rejected == 4, 10.0), sim.rejected
    np.testing.assert_array_equal(sim.cell.grasp_point(), grip0)
    assert sim.cell.step_index == 1
    send_shift(rec, 0, [1e300, -1e300, 1e300, 1e300])    # huge but finite: clipped by the workspace
    assert spin_until(executor, lambda: any(s.step == 2 for s in rec.got["cell_state"]), 10.0)
    s = rec.latest()
    assert s.rejected_commands == 4
    assert all(math.isfinite(v) for v in (s.gripper_pose.position.x, s.gripper_pose.position.y, s.reward))
    assert all(math.isfinite(v) for v in rec.latest("features").data)


def test_step_service_and_bad_reset(ros):
    from kuka_cell_msgs.msg import CellState
    from kuka_cell_msgs.srv import StepCell

    sim, rec = start(ros)
    executor = ros[1]
    bad = reset(ros, rec, tower_height=12)
    assert not bad.success and "tower_height" in bad.message
    bad = reset(ros, rec, world="reacher")
    assert not bad.success and "world" in bad.message
    ok = reset(ros, rec, task="place", layout="absolute", tower_height=4, use_seed=True, seed=2)
    assert ok.success
    req = StepCell.Request()
    req.gripper.step, req.gripper.dz = 1, 0.02
    resp = call(executor, rec.node, rec.step, req)
    assert resp.success and resp.state.step == 2 and resp.state.task == "place"
    assert resp.state.status == CellState.STATUS_RUNNING and len(resp.features.data) == 138
    req.gripper.step = 1  # stale now
    resp = call(executor, rec.node, rec.step, req)
    assert not resp.success and "step index" in resp.message


def test_bad_parameter_updates_are_refused_with_a_reason(ros):
    sim, rec = start(ros)
    results = sim.set_parameters([Parameter("tower_height", value=0)])
    assert not results[0].successful
    results = sim.set_parameters([Parameter("layout", value="relative")])  # not a pick layout
    assert not results[0].successful and "layout" in results[0].reason
    results = sim.set_parameters([Parameter("tower_height", value=5)])
    assert results[0].successful
    assert reset(ros, rec, use_seed=True, seed=1).success and sim.cell.config.tower_height == 5
    from rclpy.exceptions import InvalidParameterValueException

    with pytest.raises(InvalidParameterValueException, match="image_size"):
        SimNode(context=ros[0], parameter_overrides=[Parameter("image_size", value=3)])


def test_episode_end_is_announced_and_auto_reset_starts_the_next(ros):
    from kuka_cell_msgs.msg import EpisodeEvent

    sim, rec = start(ros, max_steps=3, auto_reset=True)
    executor = ros[1]
    first = reset(ros, rec, use_seed=True, seed=5)
    for k in (1, 2):
        assert spin_until(executor, lambda k=k: any(s.step == k and s.episode_id == first.episode_id
                                                    for s in rec.got["cell_state"]), 10.0)
        send_shift(rec, k, [0, 0, 0.01, 0])
    assert spin_until(executor, lambda: any(s.episode_id == first.episode_id + 1 for s in rec.got["cell_state"]), 10.0)
    assert spin_until(executor, lambda: [e.event for e in rec.got["episode_events"]][-2:] ==
                      [EpisodeEvent.EVENT_TRUNCATED, EpisodeEvent.EVENT_STARTED], 10.0), rec.got["episode_events"]
    ends = [s for s in rec.got["cell_state"] if s.episode_id == first.episode_id and s.step == 3]
    assert ends and ends[0].status == ends[0].STATUS_TRUNCATED
    nxt = [s for s in rec.got["cell_state"] if s.episode_id == first.episode_id + 1][0]
    assert convert.from_time(nxt.header.stamp) > convert.from_time(ends[0].header.stamp)  # clock never goes back


def test_realtime_mode_applies_commands_and_watchdog_holds(ros):
    """Commands numbered with the step they answer (as agent_node sends them) drive the arm; once the latest is
    command_timeout * rate_hz steps old the arm holds, and a command DDS delivers later than that stays stale."""
    sim, rec = start(ros, mode="realtime", rate_hz=50.0, command_timeout=0.2, publish_images="never",
                     max_steps=100000)
    executor = ros[1]
    reset(ros, rec, use_seed=True, seed=6)
    z0 = sim.cell.grasp_point()[2]
    deadline = time.monotonic() + 20.0
    while sim.cell.grasp_point()[2] <= z0 + 0.02 and time.monotonic() < deadline:  # a stream: the arm rises
        send_shift(rec, sim.cell.step_index, [0.0, 0.0, 0.01, 0.0])
        executor.spin_once(timeout_sec=0.02)
    assert sim.cell.grasp_point()[2] > z0 + 0.02
    assert spin_until(executor, lambda: sim.holding, 20.0), "watchdog did not trigger"
    z_hold, steps, rejected = sim.cell.grasp_point()[2], sim.cell.step_index, sim.rejected
    spin_until(executor, lambda: sim.cell.step_index >= steps + 10, 20.0)
    assert sim.cell.step_index >= steps + 10  # still stepping (physics runs) ...
    assert abs(sim.cell.grasp_point()[2] - z_hold) < 0.005  # ... but holding still
    assert sim.holding
    # a command answering a step 11 steps back (0.22 s at 50 Hz) arrives: stale, counted, the arm stays (the stream
    # above may still be arriving, late and stale too: this command is known by the step it answers)
    stale = sim.cell.step_index - 11
    send_shift(rec, stale, [0.0, 0.0, 0.01, 0.0])
    assert spin_until(executor, lambda: f"it answers step {stale}," in sim.last_rejection, 20.0), sim.last_rejection
    assert sim.rejected > rejected
    steps = sim.cell.step_index
    spin_until(executor, lambda: sim.cell.step_index >= steps + 5, 20.0)
    assert sim.holding and abs(sim.cell.grasp_point()[2] - z_hold) < 0.005
    # one answering the current step resumes
    rejected = sim.rejected
    send_shift(rec, sim.cell.step_index, [0.0, 0.0, 0.01, 0.0])
    assert spin_until(executor, lambda: not sim.holding, 20.0)
    assert sim.rejected == rejected  # accepted


def test_realtime_refuses_an_answer_to_an_earlier_episode_and_gives_an_episode_its_timeout(ros):
    """A command stamped with the last episode's observation (a lagging agent's answer that crossed the reset)
    is rejected whatever its step number; a new episode's first steps hold still without a watchdog line until
    command_timeout has passed."""
    from kuka_cell_msgs.msg import GripperShift

    sim, rec = start(ros, mode="realtime", rate_hz=20.0, command_timeout=1.0, publish_images="never",
                     max_steps=100000)
    executor = ros[1]
    reset(ros, rec, use_seed=True, seed=6)
    assert spin_until(executor, lambda: rec.latest() is not None and rec.latest().step >= 3, 10.0)
    old = rec.latest()
    reset(ros, rec, use_seed=True, seed=7)
    assert spin_until(executor, lambda: rec.latest() is not None and rec.latest().episode_id == old.episode_id + 1
                      and rec.latest().step >= old.step, 10.0)
    assert not sim.holding
    msg = GripperShift(step=old.step, dz=0.01)
    msg.header.stamp = old.header.stamp
    rec.shift.publish(msg)
    assert spin_until(executor, lambda: "of an earlier episode" in sim.last_rejection, 10.0), sim.last_rejection
    assert spin_until(executor, lambda: sim.holding, 10.0)  # no command of this episode within the timeout


def test_lockstep_refuses_an_answer_to_an_ended_episode_and_judges_a_reach_at_the_goal_a_success(ros):
    """A lockstep answer repeated after its step was taken, and one that crossed a reset (stamped with the last
    episode's observation), are refused whatever their step number (quietly: both are normal), and the episode goes
    on with the right answer; a reach episode truncated at the goal ends
    with an event whose ``success`` is true (the rule sim_node, the environments and the demo share)."""
    from kuka_cell_msgs.msg import EpisodeEvent, GripperShift

    sim, rec = start(ros, task="reach", layout="free", max_steps=12, reach_terminate=False, publish_images="never")
    executor = ros[1]
    reset(ros, rec, use_seed=True, seed=4)
    send_shift(rec, 1, [0.0, 0.0, 0.0, 0.0])
    assert spin_until(executor, lambda: rec.latest().step == 2, 10.0)
    send_shift(rec, 1, [0.0, 0.0, 0.0, 0.0])  # the same answer again (an agent re-sends it to a new subscriber)
    assert spin_until(executor, lambda: "step index 1 was answered already" in sim.last_rejection, 10.0)
    old = rec.latest()
    reset(ros, rec, use_seed=True, seed=5)
    assert spin_until(executor, lambda: rec.latest().episode_id == old.episode_id + 1, 10.0)
    late = GripperShift(step=2)
    late.header.stamp = old.header.stamp
    rejected = sim.rejected
    rec.shift.publish(late)
    assert spin_until(executor, lambda: sim.rejected == rejected + 1, 10.0)
    assert "of an earlier episode" in sim.last_rejection and sim.cell.step_index == 1
    for k in range(1, 12):  # straight to the goal, at most 0.05 m a step
        to_goal = np.clip(sim.cell.goal_position() - sim.cell.grasp_point(), -0.05, 0.05)
        send_shift(rec, k, [*to_goal, 0.0])
        assert spin_until(executor, lambda k=k: rec.latest().step == k + 1, 10.0)
    events = rec.got[contract.EPISODE_EVENTS]
    assert spin_until(executor, lambda: any(e.event == EpisodeEvent.EVENT_TRUNCATED for e in events), 10.0)
    end = next(e for e in events if e.event == EpisodeEvent.EVENT_TRUNCATED)
    assert end.episode_id == old.episode_id + 1 and end.steps == 12 and end.success, end


def test_reacher_world_through_the_node(ros):
    sim, rec = start(ros, world="reacher")
    executor = ros[1]
    assert reset(ros, rec, use_seed=True, seed=2).success
    from kuka_cell_msgs.msg import JointShift

    rec.joint_shift.publish(JointShift(step=1, shifts=[0.1, -0.1]))
    assert spin_until(executor, lambda: any(s.step == 2 for s in rec.got["cell_state"]), 10.0)
    assert spin_until(executor, lambda: len(rec.got[contract.camera_topic("camera")]) >= 2, 10.0)
    rec.joint_shift.publish(JointShift(step=2, shifts=[0.1]))  # wrong size
    send_shift(rec, 2, [0.1, 0, 0, 0])                          # wrong world
    assert spin_until(executor, lambda: sim.rejected == 2, 10.0)


def test_a_step_publishes_what_lockstep_clients_wait_for_first(ros):
    """features and cell_state, then the images, then camera_info, clock and joint_states (docs/interfaces.md):
    the order of the node's publish calls within one step."""
    import numpy as np

    context, _ = ros
    sim = SimNode(context=context, parameter_overrides=[Parameter("publish_images", value="always"),
                                                       Parameter("auto_reset", value=False)])
    order = []
    try:
        for pub in [sim.publish.features, sim.publish.state, sim.publish.clock, sim.publish.joints, *sim.publish.images.values(),
                    *sim.publish.info.values()]:
            def publish(data, pub=pub, real=pub.publish):
                order.append(pub.topic_name.split("/", 1)[-1])
                real(data)
            pub.publish = publish
        sim.apply(np.zeros(4))
    finally:
        sim.destroy_node()
    cams = contract.KUKA_CAMERAS
    assert order == [contract.FEATURES, contract.CELL_STATE, *map(contract.camera_topic, cams),
                     *map(contract.camera_info_topic, cams), contract.CLOCK, contract.JOINT_STATES], order


def test_the_node_says_what_it_serves_and_how_it_runs_without_pybullets_noise(tmp_path):
    """One "ready" line (world, task, mode, topics), realtime summaries, and neither pybullet's build banner nor its
    "argv[0]=" lines in the output."""
    import os
    import signal
    import subprocess
    import sys

    log = tmp_path / "sim.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "kuka_sim.ros.sim_node", "--ros-args", "-r",
                                 f"__ns:=/ready{os.getpid()}", "-p", "mode:=realtime", "-p", "rate_hz:=20.0",
                                 "-p", "summary_period:=0.5", "-p", "task:=place", "-p", "layout:=relative",
                                 "-p", "tower_height:=4"],
                                stdout=out, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while "realtime: " not in log.read_text():  # the first summary, half a second after start-up
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.1)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
    text = log.read_text()
    assert "ready: kuka world, place/relative, tower of 4, sens observations; realtime at 20 Hz" in text, text
    assert "publishes joint_states, clock, cell_state, features" in text and "takes gripper_shift" in text
    assert "pybullet build time" not in text and "argv[0]=" not in text, text
