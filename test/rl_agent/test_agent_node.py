"""agent_node in-process against sim_node over real Fast DDS: the lockstep loop, late start, bad input held."""
from __future__ import annotations

import json
import time

import numpy as np
import pytest
from helpers import spin_until
from rclpy.parameter import Parameter

from cell_base.ros import contract
from cell_base.ros.contract import LATCHED, RELIABLE
from cell_base.ros.node import NodeExit
from kuka_sim.ros.sim_node import SimNode
from rl_agent.ros.agent_node import AgentNode


def _agent(context, run, namespace="", **params):
    return AgentNode(context=context, namespace=namespace, parameter_overrides=[Parameter("policy", value=str(run))] +
                     [Parameter(k, value=v) for k, v in params.items()])


def test_agent_started_after_the_sim_closes_the_lockstep_loop(ros, tiny_policy):
    """The sim publishes step 1 before the agent exists; the latched observation still starts the loop."""
    context, executor = ros
    run, _ = tiny_policy
    sim = SimNode(context=context, parameter_overrides=[Parameter("tower_height", value=1),
                                                        Parameter("max_steps", value=6), Parameter("seed", value=5),
                                                        Parameter("publish_images", value="never")])
    executor.add_node(sim)
    for _ in range(20):
        executor.spin_once(timeout_sec=0.01)
    assert sim.cell.step_index == 1 and sim.episode_id == 1
    agent = _agent(context, run)
    executor.add_node(agent)
    # 6-step episodes with auto_reset: three whole episodes driven by the agent alone
    assert spin_until(executor, lambda: sim.episode_id >= 4 and sum(agent.episodes.values()) >= 3, 60.0), \
        (sim.episode_id, sim.cell.step_index, agent.episodes)
    assert sim.rejected == 0
    assert agent.core.sent >= 3 * 5


class Probe:
    """A plain client: publishes features/cell_state as a sim would, records gripper_shift."""

    def __init__(self, context, namespace):
        from kuka_cell_msgs.msg import CellState, Features, GripperShift
        from rclpy.node import Node

        self.node = Node("probe", context=context, namespace=namespace)
        self.features = self.node.create_publisher(Features, contract.FEATURES, LATCHED)
        self.state = self.node.create_publisher(CellState, contract.CELL_STATE, LATCHED)
        self.got = []
        self.node.create_subscription(GripperShift, contract.GRIPPER_SHIFT, self.got.append, RELIABLE)
        self.Features, self.CellState = Features, CellState

    def send(self, step, data, space="sens", world="", episode=1):
        self.send_features(step, data, space, episode)
        self.send_state(step, world, episode)

    def send_features(self, step, data, space="sens", episode=1):
        self.features.publish(self.Features(step=step, episode_id=episode, space=space, data=list(map(float, data))))

    def send_state(self, step, world="", episode=1):
        self.state.publish(self.CellState(step=step, episode_id=episode, task="pick", world=world, status=0))


def _agent_and_probe(ros, run, namespace, **params):
    """An agent_node and a Probe in a namespace of their own (relative names resolve under it, nothing of other
    tests leaks in), connected both ways."""
    context, executor = ros
    agent, probe = _agent(context, run, namespace=namespace, **params), Probe(context, namespace)
    executor.add_node(agent)
    executor.add_node(probe.node)
    assert spin_until(executor, lambda: probe.features.get_subscription_count() > 0 and
                      probe.node.count_subscribers(contract.GRIPPER_SHIFT) >= 1 and
                      agent.pub.get_subscription_count() > 0, 10.0)
    return agent, probe


def test_bad_observations_are_held_counted_and_never_published(ros, tiny_policy):
    _, executor = ros
    agent, probe = _agent_and_probe(ros, tiny_policy[0], "/held")
    probe.send(1, np.zeros(138))
    assert spin_until(executor, lambda: len(probe.got) == 1, 10.0)
    assert probe.got[0].step == 1 and abs(probe.got[0].dx) <= 0.1
    bad = np.zeros(138)
    bad[5] = np.nan
    probe.send(2, bad)
    assert spin_until(executor, lambda: sum(agent.core.held.values()) >= 1, 10.0)
    probe.send(3, np.zeros(138))
    assert spin_until(executor, lambda: len(probe.got) == 2, 10.0)
    for _ in range(20):
        executor.spin_once(timeout_sec=0.01)
    assert [m.step for m in probe.got] == [1, 3]
    assert agent.core.held["bad observation or action"] == 1


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_each_step_is_answered_once_in_any_arrival_order_and_never_an_older_one(ros, tiny_policy, mode):
    """A step's cell_state may come before or after its features, and the next step's cell_state before this
    step's features: each running step is answered exactly once; a late older step, or a step of an episode
    that has ended, is not answered."""
    _, executor = ros
    agent, probe = _agent_and_probe(ros, tiny_policy[0], f"/order_{mode}", mode=mode, rate_hz=100.0)
    obs = np.zeros(138)

    def settle():
        for _ in range(30):
            executor.spin_once(timeout_sec=0.01)

    probe.send_state(1)
    probe.send_features(1, obs)  # the state first, then the features
    assert spin_until(executor, lambda: len(probe.got) == 1, 10.0)
    probe.send_state(2)
    probe.send_state(3)  # the next step's cell_state before this step's features
    probe.send_features(2, obs)
    probe.send_features(3, obs)
    assert spin_until(executor, lambda: len(probe.got) == 3, 10.0)
    probe.send_features(2, obs)  # step 2 again, late
    probe.send_features(4, obs)  # features before their cell_state
    probe.send_state(4)
    assert spin_until(executor, lambda: len(probe.got) == 4, 10.0)
    probe.send(1, obs, episode=2)  # episode 2 ...
    assert spin_until(executor, lambda: len(probe.got) == 5, 10.0)
    probe.send(5, obs, episode=1)  # ... and a step of episode 1 after it
    settle()
    assert [(m.step) for m in probe.got] == [1, 2, 3, 4, 1]
    assert agent.core.held["out of order"] == 2 and agent.core.sent == 5


def test_a_realtime_hold_counts_each_observation_once(ros, tiny_policy):
    """Observations too old to act on are held once each, however often the realtime timer fires."""
    _, executor = ros
    agent, probe = _agent_and_probe(ros, tiny_policy[0], "/heldonce", mode="realtime", rate_hz=200.0,
                                    obs_timeout=0.001)
    probe.send_features(1, np.zeros(138))
    assert spin_until(executor, lambda: len(agent.pending) == 1, 10.0)
    time.sleep(0.01)  # the observation ages past obs_timeout before its cell_state comes
    probe.send_state(1)
    assert spin_until(executor, lambda: agent.core.held["stale observation"] == 1, 10.0)
    for _ in range(50):  # a quarter of a second of timer ticks
        executor.spin_once(timeout_sec=0.005)
    assert agent.core.held["stale observation"] == 1 and probe.got == []


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_an_observation_of_an_episode_that_is_over_is_not_answered(ros, tiny_policy, mode):
    """Realtime, an agent that lags answers steps late; once the next episode's cell_state is here, the last
    episode's steps get no answer (sim_node would take step 48 of it for a future step of the new one)."""
    _, executor = ros
    agent, probe = _agent_and_probe(ros, tiny_policy[0], f"/over{mode}", mode=mode)
    probe.send_state(48, episode=1)
    probe.send_state(1, episode=2)
    assert spin_until(executor, lambda: len(agent.states) == 2, 10.0)
    probe.send_features(48, np.zeros(138), episode=1)  # its cell_state is here, but its episode is over
    probe.send_features(1, np.zeros(138), episode=2)
    assert spin_until(executor, lambda: len(probe.got) == 1, 10.0)
    for _ in range(20):
        executor.spin_once(timeout_sec=0.01)
    assert [c.step for c in probe.got] == [1]


def test_a_feature_space_that_changes_mid_run_stops_the_node(ros, tiny_policy):
    _, executor = ros
    agent, probe = _agent_and_probe(ros, tiny_policy[0], "/changed")
    probe.send(1, np.zeros(138))
    assert spin_until(executor, lambda: len(probe.got) == 1, 10.0)
    probe.send(2, np.zeros(138), space="all")  # the same size, another space
    with pytest.raises(NodeExit, match="trained on 'sens' features but the topic carries 'all'"):
        spin_until(executor, lambda: False, 5.0)
    assert len(probe.got) == 1


def test_a_policy_that_does_not_fit_the_topic_stops_the_node(ros, tiny_policy):
    _, executor = ros
    agent, probe = _agent_and_probe(ros, tiny_policy[0], "/misfit")
    probe.send(1, np.zeros(10), space="none")
    with pytest.raises(NodeExit, match="trained on 'sens' features but the topic carries 'none'"):
        spin_until(executor, lambda: False, 5.0)
    assert probe.got == []


def test_a_sim_with_another_grasp_point_than_the_policy_stops_the_node_before_any_command(ros, tiny_policy):
    """The policy (card: fingers) asks the cell_state publisher for its grasp_point; a link sim is refused."""
    context, executor = ros
    run, card = tiny_policy
    assert card["env_kwargs"]["grasp_point"] == "fingers"
    sim = SimNode(context=context, namespace="/otherpoint", parameter_overrides=[
        Parameter("tower_height", value=1), Parameter("grasp_point", value="link"),
        Parameter("publish_images", value="never")])
    agent = _agent(context, run, namespace="/otherpoint")
    executor.add_node(sim)
    executor.add_node(agent)
    with pytest.raises(NodeExit, match="trained on cells with grasp_point=fingers and /otherpoint/sim_node runs "
                                       "grasp_point=link"):
        spin_until(executor, lambda: False, 10.0)
    assert sim.cell.step_index == 1 and agent.core.sent == 0  # no command went out


def test_a_kuka_driver_without_a_grasp_point_parameter_is_driven_unchecked(ros, tiny_policy):
    """A publisher of cell_state that is not sim_node (a real arm's driver): nothing to compare, the loop runs."""
    _, executor = ros
    agent, probe = _agent_and_probe(ros, tiny_policy[0], "/driver")
    probe.send(1, np.zeros(138), world="kuka")
    assert spin_until(executor, lambda: len(probe.got) == 1, 10.0)
    assert agent.cell_check.done and agent.cell_check.sim == "/driver/probe"


def test_missing_policy_fails_at_start_up(ros, tmp_path):
    context, _ = ros
    with pytest.raises(ValueError, match="no policy at"):
        _agent(context, tmp_path / "missing")


def test_agent_started_before_the_sim_closes_the_loop_in_realtime_mode(ros, tiny_policy):
    """Agent first, sim second, both realtime: the agent publishes at its rate for the fresh observation."""
    context, executor = ros
    run, _ = tiny_policy
    agent = _agent(context, run, namespace="/rt", mode="realtime", rate_hz=50.0)
    executor.add_node(agent)
    for _ in range(10):
        executor.spin_once(timeout_sec=0.01)
    sim = SimNode(context=context, namespace="/rt", parameter_overrides=[
        Parameter("mode", value="realtime"), Parameter("rate_hz", value=20.0), Parameter("tower_height", value=1),
        Parameter("publish_images", value="never"), Parameter("seed", value=2)])
    executor.add_node(sim)
    assert spin_until(executor, lambda: agent.core is not None and agent.core.sent >= 10 and sim.cell.step_index >= 5,
                      30.0), (agent.core and agent.core.sent, sim.cell.step_index)
    assert sim.rejected == 0


def test_sim_and_agent_processes_close_the_loop_and_stop_cleanly_on_signals(tiny_policy):
    """kuka-cell sim and kuka-cell agent as two processes: the loop runs; SIGINT (agent) and SIGTERM (sim) exit 0."""
    import os
    import signal
    import subprocess
    import sys
    import time

    run, _ = tiny_policy
    ns = f"/procs{os.getpid()}"
    cli = [sys.executable, "-m", "cell_apps.cli"]
    import tempfile

    sim_log = tempfile.TemporaryFile(mode="w+")  # a file, not a pipe nobody reads while the sim runs
    sim = subprocess.Popen(cli + ["sim", "--ros-args", "-r", f"__ns:={ns}", "-p", "tower_height:=1", "-p", "max_steps:=6",
                                  "-p", "publish_images:=never"], stdout=sim_log, stderr=subprocess.STDOUT, text=True)
    agent = subprocess.Popen(cli + ["agent", "--ros-args", "-r", f"__ns:={ns}", "-p", f"policy:={run}"],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    deadline = time.monotonic() + 90
    while sum("episode" in line and "steps" in line for line in lines) < 2:  # two episodes driven to their end
        assert time.monotonic() < deadline and agent.poll() is None and sim.poll() is None, "".join(lines)
        lines.append(agent.stdout.readline())
    agent.send_signal(signal.SIGINT)
    agent_out = "".join(lines) + agent.communicate(timeout=60)[0]
    sim.send_signal(signal.SIGTERM)
    sim.wait(timeout=60)
    sim_log.seek(0)
    sim_out = sim_log.read()
    assert agent.returncode == 0 and "Traceback" not in agent_out, agent_out
    assert sim.returncode == 0 and "Traceback" not in sim_out, sim_out


def test_with_no_policy_parameter_the_bundled_policy_drives_the_default_episode(ros):
    """kuka-cell sim + kuka-cell agent out of the box: the bundled Pick/sens policy loads and picks."""
    from rl_agent.bundled_models import bundled_policy
    assert bundled_policy("pick", "sens") is not None, "the bundled policy is missing from rl_agent/models"
    context, executor = ros
    sim = SimNode(context=context, namespace="/bundled", parameter_overrides=[Parameter("seed", value=3),
                                                                              Parameter("publish_images", value="never")])
    agent = AgentNode(context=context, namespace="/bundled")
    executor.add_node(sim)
    executor.add_node(agent)
    assert spin_until(executor, lambda: agent.episodes["success"] >= 2, 60.0), (agent.episodes, sim.cell.step_index)
    assert agent.core.policy.run.name == "pick3-sens" and sim.rejected == 0


def test_a_latent_that_meets_a_restarted_simulator_before_its_cell_state_is_answered(ros, tiny_models):
    """Latents are matched to cell_state by stamp, and a restarted simulator stamps from 0 again: its first latent
    can arrive before its first cell_state and match the old run's state of that stamp. It is not answered then
    (that episode is over), nor dropped: the new run's cell_state clears the old run's states and it is answered."""
    from kuka_cell_msgs.msg import CellState, JointShift, LatentState
    from rclpy.node import Node

    from perception_vae.model import digest
    context, executor = ros
    agent = _agent(context, tiny_models / "policy", namespace="/resim")
    probe = Node("probe", context=context, namespace="/resim")
    latent = probe.create_publisher(LatentState, contract.LATENT, contract.LATCHED_QUEUE)
    state = probe.create_publisher(CellState, contract.CELL_STATE, contract.LATCHED_QUEUE)
    got = []
    probe.create_subscription(JointShift, contract.JOINT_SHIFT, got.append, RELIABLE)
    executor.add_node(agent)
    executor.add_node(probe)
    assert spin_until(executor, lambda: latent.get_subscription_count() > 0 and state.get_subscription_count() > 0
                      and agent.pub_joint.get_subscription_count() > 0, 10.0)
    z, model_id = np.zeros(8), digest(tiny_models / "vae.pt")

    def send(what, episode, step, nanosec):
        if what == "state":
            m = CellState(step=step, episode_id=episode, task="reach", world="reacher", status=0)
        else:
            m = LatentState(step=step, model_id=model_id, mean=[float(v) for v in z])
        m.header.stamp.nanosec = nanosec
        (state if what == "state" else latent).publish(m)

    for n, (episode, step, ns) in enumerate([(1, 1, 0), (1, 2, 10_000_000), (2, 1, 300_000_000)]):
        send("state", episode, step, ns)
        assert spin_until(executor, lambda n=n: len(agent.states) == n + 1, 10.0)
        send("latent", episode, step, ns)
        assert spin_until(executor, lambda n=n: len(got) == n + 1, 10.0)
    send("latent", 1, 1, 0)  # the restarted simulator's step 1, before its cell_state
    for _ in range(20):
        executor.spin_once(timeout_sec=0.01)
    assert len(got) == 3
    send("state", 1, 1, 0)
    assert spin_until(executor, lambda: len(got) == 4, 10.0)
    assert [c.step for c in got] == [1, 2, 1, 1]


@pytest.fixture(scope="module")
def her_policy(tmp_path_factory):
    """(run dir, VAE path) of a tiny goal-conditioned SAC + HER Reacher policy on a tiny VAE's latents (seconds)."""
    from helpers import save_tiny_reacher_vae

    from rl_agent.config import TrainConfig
    from rl_agent.train import train
    out = tmp_path_factory.mktemp("her")
    save_tiny_reacher_vae(out / "vae.pt")
    tc = TrainConfig(world="reacher", task="reach", obs="latent", vae=str(out / "vae.pt"), reward="state-similarity",
                     algo="sac", her=True, goal_conditioned=True, goal="random", max_steps=5, total_steps=40, n_envs=1,
                     batch_size=8, learning_starts=10, buffer_size=100, eval_episodes=0, net=(8,))
    train(tc, out / "policy", progress=False, subprocess_envs=False)
    return out / "policy", out / "vae.pt"


def test_a_goal_conditioned_policy_acts_on_latent_and_goal_latent_and_holds_without_a_goal(ros, her_policy):
    from kuka_cell_msgs.msg import CellState, JointShift, LatentState
    from rclpy.node import Node

    from perception_vae.model import digest
    from rl_agent.policy import Policy
    context, executor = ros
    run, vae = her_policy
    agent = _agent(context, run, namespace="/gc")
    assert agent.goal_conditioned
    probe = Node("probe", context=context, namespace="/gc")
    latent = probe.create_publisher(LatentState, contract.LATENT, LATCHED)
    goal = probe.create_publisher(LatentState, contract.GOAL_LATENT, LATCHED)
    state = probe.create_publisher(CellState, contract.CELL_STATE, LATCHED)
    got = []
    probe.create_subscription(JointShift, contract.JOINT_SHIFT, got.append, RELIABLE)
    executor.add_node(agent)
    executor.add_node(probe)
    assert spin_until(executor, lambda: goal.get_subscription_count() > 0 and latent.get_subscription_count() > 0
                      and agent.pub_joint.get_subscription_count() > 0, 10.0)
    rng = np.random.default_rng(1)
    z, zg = rng.normal(size=8), rng.normal(size=8)
    model_id = digest(vae)

    def msg(values, step, sec):
        m = LatentState(step=step, model_id=model_id, mean=[float(v) for v in values])
        m.header.stamp.sec = sec
        return m

    s = CellState(step=1, episode_id=1, task="reach", world="reacher", status=CellState.STATUS_RUNNING)
    s.header.stamp.sec = 7
    state.publish(s)
    latent.publish(msg(z, 1, 7))
    for _ in range(40):  # no goal latent yet: held, nothing is sent
        executor.spin_once(timeout_sec=0.01)
    assert got == []
    goal.publish(msg(-zg, 0, 6))  # a goal older than the episode's first cell_state (stamp 7): the last episode's
    for _ in range(40):
        executor.spin_once(timeout_sec=0.01)
    assert got == [] and agent.goal.latest is not None
    goal.publish(msg(zg, 0, 7))  # this episode's goal (sim_node stamps it with the first step's stamp)
    assert spin_until(executor, lambda: len(got) == 1, 10.0)  # the 0.1 s timer answers the waiting observation
    want = np.clip(Policy(run).shift(np.concatenate([z, zg])), -0.5, 0.5)
    assert got[0].step == 1 and np.allclose(got[0].shifts, want, atol=1e-5), (list(got[0].shifts), want)


def test_a_real_cell_agent_answers_each_latent_once_and_repeats_nothing_to_a_new_subscriber(ros):
    """cell:=real with the bundled Kuka latent policy: no command before a goal or without the arm's joint_states,
    one per latent after them, none repeated when another node subscribes to the commands, and none past the step
    limit."""
    from kuka_cell_msgs.msg import GripperShift, LatentState
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from rl_agent.bundled_models import MODELS
    context, executor = ros
    model_id = json.loads((MODELS / "kuka-reach-latent" / "card.json").read_text())["vae_model_id"]
    agent = AgentNode(context=context, parameter_overrides=[Parameter("cell", value="real"),
                                                             Parameter("max_steps", value=4)])
    probe = Node("probe", context=context)
    for n in (agent, probe):
        executor.add_node(n)
    latent = probe.create_publisher(LatentState, contract.LATENT, LATCHED)
    goal = probe.create_publisher(LatentState, contract.GOAL_LATENT, LATCHED)
    joints = probe.create_publisher(JointState, contract.JOINT_STATES, RELIABLE)
    got, later = [], []
    probe.create_subscription(GripperShift, contract.GRIPPER_SHIFT, got.append, RELIABLE)
    assert spin_until(executor, lambda: latent.get_subscription_count() and agent.pub.get_subscription_count())
    rng = np.random.default_rng(0)

    def send(pub, sec):
        m = LatentState(model_id=model_id, mean=[float(v) for v in rng.normal(size=256)])
        m.header.stamp.sec = sec
        pub.publish(m)

    send(latent, 1)  # no goal yet: not answered
    send(goal, 2)
    send(latent, 2)  # a goal, but no joint_states yet: held
    assert spin_until(executor, lambda: len(agent.pending) == 2 and agent.goal.latest is not None) and not got
    joints.publish(JointState(name=["J0"], position=[0.0]))
    assert spin_until(executor, lambda: len(got) == 1, 10.0)
    assert got[0].step == 0 and got[0].header.stamp.sec == 2
    probe.create_subscription(GripperShift, contract.GRIPPER_SHIFT, later.append, RELIABLE)
    assert spin_until(executor, lambda: agent.pub.get_subscription_count() == 2, 10.0)
    for sec in (3, 4, 5):  # steps 2 and 3 of 4 observations are answered, the fourth is the episode's last
        joints.publish(JointState(name=["J0"], position=[0.0]))
        send(latent, sec)
        assert spin_until(executor, lambda sec=sec: agent.episodes_own.last == (sec, 0) and not agent.pending, 10.0)
    assert spin_until(executor, lambda: len(later) >= 2, 10.0)
    assert [m.header.stamp.sec for m in got] == [2, 3, 4], "a command repeated or one past the step limit"
    assert agent.episodes_own.ended.startswith("step limit")
