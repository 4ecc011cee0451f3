"""What the tests share: deadline waits on a spinning executor, service calls, a client node that records every
topic of the contract, sim_node started in-process, and a tiny seeded VAE. Test modules import it as
``helpers`` (pytest.ini puts test/ on the path); fixtures stay in conftest.py."""
from __future__ import annotations

import re
import time
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
import rclpy
import rerun.chunk as chunk
import torch
from kuka_cell_msgs.msg import CellState, EpisodeEvent, Features, GripperShift, JointShift
from kuka_cell_msgs.srv import ResetCell, StepCell
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState

from cell_apps.view_address import free_port  # noqa: F401  (the tests' servers: the view's own helper)
from cell_base.ros import contract
from kuka_sim.ros.sim_node import SimNode
from perception_vae.model import ActionVAE, StateVAE, VAEConfig, save_checkpoint
from rl_agent.policy import PolicyError

REPO = Path(__file__).resolve().parents[1]
"""The repository (tests read its docs, launch file and scripts)."""


def spin_until(executor, predicate, timeout: float = 10.0) -> bool:
    """Spin ``executor`` until ``predicate()`` is true or the deadline passes; returns predicate()."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return bool(predicate())
        executor.spin_once(timeout_sec=0.02)
    return True


def call(executor, node, client, request, timeout: float = 10.0):
    """Call a service asynchronously and spin until its future is done (asserted)."""
    assert client.wait_for_service(timeout_sec=timeout), f"service {client.srv_name} not available"
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, executor=executor, timeout_sec=timeout)
    assert future.done(), f"service {client.srv_name} did not answer within {timeout} s"
    return future.result()


class ContractClient:
    """A client node that records every topic of the contract (``got[topic]``: the messages, in order) and holds
    the command publishers and the reset and step clients."""

    def __init__(self, context, world="kuka"):
        self.node = Node("recorder", context=context)
        self.got: dict[str, list] = {}
        cams = list(contract.CAMERAS[world])
        topics = [(contract.CELL_STATE, CellState, contract.RELIABLE), (contract.FEATURES, Features, contract.RELIABLE),
                  (contract.CLOCK, Clock, contract.RELIABLE), (contract.JOINT_STATES, JointState, contract.RELIABLE),
                  (contract.EPISODE_EVENTS, EpisodeEvent, contract.EVENTS)]
        for cam in cams:
            topics += [(contract.camera_topic(cam), Image, contract.SENSOR),
                       (contract.camera_info_topic(cam), CameraInfo, contract.SENSOR),
                       (contract.goal_image_topic(cam), Image, contract.LATCHED)]
        for topic, typ, qos in topics:
            self.got[topic] = []
            self.node.create_subscription(typ, topic, self.got[topic].append, qos)
        self.shift = self.node.create_publisher(GripperShift, contract.GRIPPER_SHIFT, contract.RELIABLE)
        self.joint_shift = self.node.create_publisher(JointShift, contract.JOINT_SHIFT, contract.RELIABLE)
        self.reset = self.node.create_client(ResetCell, contract.RESET_SERVICE)
        self.step = self.node.create_client(StepCell, contract.STEP_SERVICE)
        self.cams = cams

    def latest(self, topic=contract.CELL_STATE):
        return self.got[topic][-1] if self.got[topic] else None


def start(ros, world="kuka", **params):
    """sim_node (images always, ``auto_reset`` off unless given) and a ContractClient in the ``ros`` executor."""
    context, executor = ros
    overrides = [Parameter(k, value=v) for k, v in {"publish_images": "always", "auto_reset": False,
                                                     **params}.items()]
    if world == "reacher":
        overrides += [Parameter("world", value="reacher"), Parameter("task", value="reach"),
                      Parameter("layout", value="free"), Parameter("observation_space", value="images")]
    sim = SimNode(context=context, parameter_overrides=overrides)
    rec = ContractClient(context, world)
    executor.add_node(sim)
    executor.add_node(rec.node)
    assert spin_until(executor, lambda: rec.shift.get_subscription_count() > 0, 10.0)
    return sim, rec


def reset(ros, rec, **fields):
    """Clear what ``rec`` recorded, then call the reset service with ``fields``; its answer."""
    for v in rec.got.values():
        v.clear()
    resp = call(ros[1], rec.node, rec.reset, ResetCell.Request(**fields))
    return resp


def send_shift(rec, step, d, frame=""):
    """Publish a gripper shift (dx, dy, dz, dyaw) answering ``step``."""
    msg = GripperShift(step=step, dx=float(d[0]), dy=float(d[1]), dz=float(d[2]), dyaw=float(d[3]))
    msg.header.frame_id = frame
    rec.shift.publish(msg)


TINY_REACHER_VAE = dict(image_size=32, in_channels=3, latent_dim=8, channels=(8, 16, 16), action_dim=2,
                        action_hidden=16)
"""An untrained action-regularised Reacher VAE small enough for tests (32x32 images, 8-d latent)."""


def save_tiny_reacher_vae(path):
    """Write the tiny Reacher VAE checkpoint (seeded: the same weights every time) to ``path``; return it."""
    torch.manual_seed(0)
    c = VAEConfig(kind="action", **TINY_REACHER_VAE)
    save_checkpoint(path, StateVAE(c), ActionVAE(c))
    return path


def scalars(run: Path, tag: str) -> list[tuple[int, float]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = []
    for d in sorted((run / "tb").iterdir()):
        acc = EventAccumulator(str(d))
        acc.Reload()
        if tag in acc.Tags()["scalars"]:
            out += [(e.step, e.value) for e in acc.Scalars(tag)]
    return sorted(out)


class Still:
    """A policy that never moves (its success rate and trace are known exactly)."""

    obs_size, action_size = 138, 4
    env_kwargs = {"world": "kuka", "task": "pick", "observation_space": "sens"}
    card = {"config": {"all_max_blocks": 19}}
    action_scale = np.array([0.1, 0.1, 0.1, 0.5])

    def act(self, obs, deterministic=True):
        return np.zeros(4)

    def shift(self, obs, deterministic=True):
        return np.zeros(4)


class Fixed(Still):
    def __init__(self, shift):
        self._shift = np.asarray(shift, dtype=np.float64)

    def shift(self, obs, deterministic=True):
        obs = np.asarray(obs, dtype=np.float64).reshape(-1)
        if obs.shape != (self.obs_size,) or not np.all(np.isfinite(obs)):
            raise PolicyError("bad observation")
        return self._shift




def rrd_rows(rrd) -> Counter:
    """Entity path -> rows logged, from a .rrd file (whole or still being written)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a file still being written has no footer yet: read it whole
        summary = chunk.RrdReader(str(rrd)).stream().collect().summary()
    out = Counter()
    for entity, n in re.findall(r"^(\S+) rows=(\d+)", summary, re.M):
        out[entity.lstrip("/")] += int(n)
    return out
