"""perception_node: camera images -> VAE latent (LatentState) and state-similarity reward (Reward).

Thin node: messages <-> numpy; pairing, encoding and the reward live in
``perception_vae.core`` (no rclpy). Subscribes the cameras of the checkpoint's world
(Kuka: ``camera_xz/image_raw`` + ``camera_yz/image_raw``, 6 channels; Reacher:
``camera/image_raw``, 3 channels; sensor QoS), their ``goal/...`` images (latched) and
``cell_state`` (for each stamp's step). For every stamp whose images are all there it
publishes one ``latent`` (the encoder mean, ``model_id`` = checkpoint digest) and, once a
goal has been seen, one ``reward`` (-||z - z_goal||^2 and the distance), both with the
images' stamp and step (images that arrive before their step's ``cell_state`` wait for it;
0 when there is no cell_state publisher, e.g. a bag of images only). A new goal pair changes
the reward from the next observation on, and is published as ``goal_latent`` (latched; what a
goal-conditioned policy observes beside ``latent``); an observation encoded before any goal gets
its reward when the first goal arrives. An episode's first observation (step 1) whose images came
before that episode's goal images (sim_node gives both the same stamp) gets its reward when they
arrive, against its own goal, not the last episode's; a newer observation first releases it with the
goal there is.
Malformed images, images that do not fit the checkpoint, unpaired or stale images and
observations before any goal are counted and logged once per burst; nothing is published
from them (no reward without a goal).
"""
from __future__ import annotations

from collections import Counter, OrderedDict
from pathlib import Path

from kuka_cell_msgs.msg import CellState, LatentState, Reward
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from sensor_msgs.msg import Image

from cell_base import cdr, convert
from cell_base.params import ParamSpec, busy_wait_spec, spin_spec
from cell_base.ros import contract
from cell_base.ros.node import declare, parse_cli, run_node
from perception_vae.bundled_models import BUNDLED_VAE
from perception_vae.core import ENGINES, Encoder, Pairing, reward

SPECS = [
    ParamSpec("checkpoint", "", "VAE checkpoint (kuka-cell train-vae); empty: the bundled one for world"),
    ParamSpec("world", "kuka", "which cameras to pair when checkpoint is empty", choices=("kuka", "reacher")),
    ParamSpec("device", "cpu", "torch device of the encoder", choices=("cpu", "cuda")),
    ParamSpec("engine", "auto", "what runs the encoder: onnxruntime (CPU, 2-2.5x faster here than torch eager; "
              "the checkpoint exported with torch.onnx, cached), torch, or auto (onnxruntime on the CPU when it "
              "imports, else torch)", choices=ENGINES, read_only=True),
    ParamSpec("torch_threads", 1, "CPU threads of the encoder, torch or onnxruntime (1: measured 1.4 ms per Kuka "
              "encode with torch beside a busy process, 160 ms with torch's default of one thread per core)", min=1,
              max=256, read_only=True),
    ParamSpec("image_depth", 5, "QoS depth of the camera subscriptions (best effort; 5 = the sensor-data profile). "
              "A bag replayed faster than the encoder keeps up needs more: a full queue drops the oldest image",
              min=1, max=10000, read_only=True),
    ParamSpec("queue_size", 8, "stamps kept while waiting for the other camera (older ones are dropped, counted)",
              min=1, max=1000),
    spin_spec("images and cell_state"),
    busy_wait_spec("the next images"),
]


class _Misfit:
    """What a camera's image that does not fit the model leaves in the pairing: the reason."""

    __slots__ = ("why",)

    def __init__(self, why: str):
        self.why = why


EXPECTED_AT_START = ("no_goal",)
"""Problem kinds that a normal start shows (the first images can beat the latched goal images): logged as info."""


class PerceptionNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs):
        super().__init__("perception_node", **kwargs)
        p = self.params = declare(self, SPECS)
        self.fast_spin = p["spin"] == "fast"  # cell_base.ros.node.spin reads it
        self.busy_wait = p["busy_wait_us"] * 1e-6  # (read by cell_base.ros.node.spin)
        import torch

        torch.set_num_threads(p["torch_threads"])
        path = Path(p["checkpoint"]) if p["checkpoint"] else BUNDLED_VAE[p["world"]]
        if not p["checkpoint"] and not path.exists():
            raise ValueError(f"no bundled VAE for the {p['world']} world at {path}; pass -p checkpoint:=MODEL.pt")
        from perception_vae.model import CheckpointError
        try:
            self.encoder = Encoder(path, device=p["device"], engine=p["engine"], threads=p["torch_threads"])
        except CheckpointError as exc:
            raise ValueError(str(exc)) from None
        ch = self.encoder.config.in_channels
        if ch not in (3, 6):
            raise ValueError(f"{path} takes {ch} channels; the cells have 1 camera (3) or 2 cameras (6)")
        self.cameras = contract.KUKA_CAMERAS if ch == 6 else contract.REACHER_CAMERAS
        # the pairings hold each image's Encoder.part, made as it arrives (a camera's share of the first layer,
        # while sim_node still renders the other camera): only the last camera's part is on the lockstep path
        self.pairing = Pairing(self.cameras, p["queue_size"], join=list)
        # goal images come once per episode from one latched writer: older ones than the last are a new simulator's
        self.goal_pairing = Pairing(self.cameras, 4, join=list, new_timeline_s=0.0)
        self.state_stamp = None  # the newest cell_state's stamp; one from one writer never goes back in a run
        self.z_goal = None
        self._pending = None  # (z, header, stamp) of an encoded pair whose cell_state has not arrived yet
        self._unrewarded = None  # (z, header, step) of the latest observation, published before any goal
        self.goal_stamp = None  # stamp of the goal images that z_goal encodes
        # (z, header, step) of an episode's first observation whose goal images (same stamp) are still on their way
        self._awaiting_goal = None
        self.steps: OrderedDict[tuple[int, int], int] = OrderedDict()
        # camera -> (stamp, message) of its newest image dropped as stale since the last encoded one: a restarted
        # simulator's first images can come before the cell_state that shows its clock went back
        self._stale: dict[str, tuple[tuple[int, int], bytes]] = {}
        self.counts = Counter()
        self._burst: Counter = Counter()
        # latched (reliable, transient local, depth 1): an agent that starts later gets the current step's latent
        # no QoS-event handlers on the publishers (rclpy's defaults are waitables every executor iteration walks,
        # as in sim_node); subscribers keep theirs, so incompatible QoS is still reported

        quiet = PublisherEventCallbacks(use_default_callbacks=False)
        quiet_sub = SubscriptionEventCallbacks(use_default_callbacks=False)  # (the camera subscriptions keep theirs)
        self.pub_latent = self.create_publisher(LatentState, contract.LATENT, contract.LATCHED, event_callbacks=quiet)
        self.pub_reward = self.create_publisher(Reward, contract.REWARD, contract.LATCHED, event_callbacks=quiet)
        self.pub_goal_latent = self.create_publisher(LatentState, contract.GOAL_LATENT, contract.LATCHED,
                                                     event_callbacks=quiet)
        # cell_state first: where a step's cell_state and images wait together, the step is known before its images
        self.create_subscription(CellState, contract.CELL_STATE, self._on_state, contract.LATCHED,
                                 event_callbacks=quiet_sub, raw=True)

        image_qos = contract.sensor(p["image_depth"])
        for cam in self.cameras:
            lost = SubscriptionEventCallbacks(message_lost=lambda info, c=cam: self._on_lost(c, info.total_count_change))
            self.create_subscription(Image, contract.camera_topic(cam), lambda m, c=cam: self._on_image(c, m, False),
                                     image_qos, raw=True, event_callbacks=lost)
            self.create_subscription(Image, contract.goal_image_topic(cam), lambda m, c=cam: self._on_image(c, m, True),
                                     contract.LATCHED, event_callbacks=quiet_sub, raw=True)
        self.get_logger().info(f"VAE {path} ({self.encoder.config.kind}, model_id {self.encoder.model_id}, encoder "
                               f"on {self.encoder.engine}) on {', '.join(self.cameras)}")

    def _problem(self, kind: str, why: str) -> None:
        """Count a problem of ``kind``; log it once per burst (a warning, but for what a start-up is: no goal
        images before the simulator's first ones arrive)."""
        self.counts[kind] += 1
        self._burst[kind] += 1
        if self._burst[kind] != 1:
            return
        until = "goal images come" if kind == "no_goal" else "an observation is encoded"
        text = f"{why} (further '{kind}' problems are counted until {until})"
        if kind in EXPECTED_AT_START:  # (one call site per severity: rclpy refuses to change a site's severity)
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)

    def _on_lost(self, cam: str, n: int) -> None:
        """Images that the (best-effort) transport lost before they arrived: said, not silence."""
        for _ in range(n):
            self._problem("lost", f"images on {contract.camera_topic(cam)} were lost on the way (best effort): an image "
                                  f"much larger than the model's {self.encoder.config.image_size}x"
                                  f"{self.encoder.config.image_size} may never arrive whole")

    def _on_state(self, data: bytes) -> None:
        try:
            sec, nanosec, step = cdr.read_stamp_step(data)  # all it needs of the CellState (raw: no message object)
        except ValueError as exc:
            return self._problem("malformed", f"malformed cell_state: {exc}")
        stamp = (sec, nanosec)
        went_back = self.state_stamp is not None and stamp < self.state_stamp
        if went_back:  # a restarted simulator, a bag played again
            self.pairing.restart()
            self.steps.clear()
            self._new_timeline(stamp, False, "cell_state stamped before the last one")
        self.state_stamp = stamp
        self.steps[stamp] = step
        while len(self.steps) > 256:
            self.steps.popitem(last=False)
        if self._pending is not None and self._pending[2] == stamp:  # its images came first: now it has its step
            z, header, _ = self._pending
            self._pending = None
            self._emit(z, header, step)
        if went_back:
            self._replay_stale(stamp)

    def _replay_stale(self, since: tuple[int, int]) -> None:
        """After a new timeline began at ``since``, the images dropped as stale that are stamped from it on were
        the new timeline's all along: pair them again (a lockstep simulator sends a step's images only so often)."""
        held, self._stale = self._stale, {}
        for cam, (stamp, data) in held.items():
            if stamp >= since:
                self._on_image(cam, data, False)

    def _on_image(self, cam: str, data: bytes, goal: bool) -> None:
        try:  # raw: read straight from the serialized bytes (cell_base.cdr), no rclpy message object
            msg = cdr.read_image(data)
            img = convert.image_array(msg)
        except ValueError as exc:
            return self._problem("malformed", f"malformed image on {cam}: {exc}")
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        head = (stamp[0], stamp[1], msg.header.frame_id)  # what the latent and the reward carry of the images
        stale = self.pairing.dropped["stale"]
        parts = self._pair(cam, stamp, img, goal)
        if parts is None:
            if not goal and self.pairing.dropped["stale"] > stale:
                self._stale[cam] = (stamp, data)
            return
        if not goal:
            self._stale.clear()
        misfits = [x.why for x in parts if isinstance(x, _Misfit)]
        if misfits:
            return self._problem("mismatch", f"{'goal ' if goal else ''}{misfits[0]}")
        z = self.encoder.combine(parts)
        if goal:
            self._on_goal(z, head, stamp)
        else:
            self._on_latent(z, head, stamp)

    def _pair(self, cam: str, stamp: tuple[int, int], img, goal: bool):
        """This camera's encoder part (run as soon as its image is here) into the pairing; every camera's parts
        once the stamp is complete, else None."""
        pairing = self.goal_pairing if goal else self.pairing
        try:
            part = self.encoder.part(self.cameras.index(cam), img)
        except ValueError as exc:  # the image does not fit the model (Encoder.check_image says why)
            # a misfit still pairs, so that its observation counts once as a mismatch (not its partner as unpaired)
            part = _Misfit(str(exc))
        before, timeline = pairing.dropped["unpaired"] + pairing.dropped["stale"], pairing.timelines
        parts = pairing.add(cam, stamp, part)
        if pairing.dropped["unpaired"] + pairing.dropped["stale"] > before:  # a duplicate (a re-send) is no problem
            self._problem("unpaired", "images without a partner of the same stamp, or stale ones, were dropped")
        if pairing.timelines != timeline:
            why = ("goal images stamped before the last goal's" if goal else
                   f"images older than the last pair by more than {pairing.new_timeline_s:g} s")
            self._new_timeline(stamp, goal, why)
        return parts

    def _new_timeline(self, stamp: tuple[int, int], goal: bool, why: str) -> None:
        """The stamps went back (a restarted simulator, a bag played again, the pair after a future stamp): what
        belongs to the old timeline goes, and the encoding goes on (docs/interfaces.md, "Restarts")."""
        self.get_logger().warning(f"a new timeline: {why}, at {stamp[0]}.{stamp[1]:09d} s (a restarted simulator "
                                  "or a replayed bag); starting afresh")
        self.counts["new_timeline"] += 1
        if goal:
            return
        # what is stamped after ``stamp`` belongs to the old timeline (after a future stamp, the steps of the run
        # before it are still this timeline's)
        for later in [s for s in self.steps if s > stamp]:
            del self.steps[later]
        if self.state_stamp is not None and self.state_stamp > stamp:
            self.state_stamp = None
        self._pending = self._unrewarded = self._awaiting_goal = None
        if self.goal_stamp is not None and self.goal_stamp > stamp:
            self.z_goal = self.goal_stamp = None  # the old timeline's goal: the rewards wait for the new one

    def _on_goal(self, z, head: tuple[int, int, str], stamp: tuple[int, int]) -> None:
        self.z_goal, self.goal_stamp = z, stamp
        self._end_bursts(["no_goal"])
        # what a goal-conditioned agent observes beside latent
        self.pub_goal_latent.publish(cdr.latent_state(*head, 0, z, self.encoder.model_id))
        self.get_logger().info("new goal images: the reward changes from the next observation on")
        if self._unrewarded is not None:  # the latest observation came before any goal: its reward now
            self._publish_reward(*self._unrewarded)
            self._unrewarded = None
        if self._awaiting_goal is not None and stamp >= self._awaiting_goal[1][:2]:
            self._publish_reward(*self._awaiting_goal)  # the episode's first observation, with its own goal
            self._awaiting_goal = None

    def _end_bursts(self, kinds) -> None:
        """The bursts of ``kinds`` are over: say how many problems each counted."""
        for kind in kinds:
            if (n := self._burst.pop(kind, 0)) > 1:
                self.get_logger().info(f"{n} '{kind}' problems in that burst")

    def _on_latent(self, z, head: tuple[int, int, str], stamp: tuple[int, int]) -> None:
        self._end_bursts([k for k in self._burst if k != "no_goal"])  # (a missing goal is not cured by encoding)
        if self._pending is not None:  # a newer pair: the older one's cell_state is not coming
            self._emit(self._pending[0], self._pending[1], 0)
            self._pending = None
        if stamp not in self.steps and self.count_publishers(contract.CELL_STATE) > 0:
            # the images beat their cell_state here (two topics, no order between them): wait for it, so the
            # latent carries its step (an agent matches latents to cell_state by stamp, either way)
            self._pending = (z, head, stamp)
            return
        self._emit(z, head, self.steps.get(stamp, 0))

    def _emit(self, z, head: tuple[int, int, str], step: int) -> None:
        """Publish the reward of the images with header ``head`` (sec, nanosec, frame_id), then their latent: a
        lockstep client that waits for the reward gets it one publish sooner (clients match the two by stamp).
        Both go out serialized (cell_base.cdr, no message objects): bench/lockstep_trace.py measured 108 and
        158 us per publish as message objects, on a path that adds to every lockstep step."""
        latent = cdr.latent_state(*head, step, z, self.encoder.model_id)
        self.counts["encoded"] += 1
        if self._awaiting_goal is not None:  # a newer observation: that episode's goal images are not coming
            self._publish_reward(*self._awaiting_goal)
            self._awaiting_goal = None
        if self.z_goal is None:
            self.pub_latent.publish(latent)
            self._unrewarded = (z, head, step)
            return self._problem("no_goal", "no goal images yet: latents are published, rewards are not")
        self._unrewarded = None
        if step == 1 and self.goal_stamp is not None and head[:2] > self.goal_stamp:
            # sim_node stamps a new episode's goal images with its first step's stamp, on another topic: these
            # images beat them here. The reward waits for them (the latent goes out now), else it would measure
            # the distance to the last episode's goal (seen: a demo's first reward differing from run to run)
            self.pub_latent.publish(latent)
            self._awaiting_goal = (z, head, step)
            return
        self._publish_reward(z, head, step)
        self.pub_latent.publish(latent)

    def _publish_reward(self, z, head: tuple[int, int, str], step: int) -> None:
        r, d = reward(z, self.z_goal)
        self.pub_reward.publish(cdr.reward(*head, step, r, d))


DESCRIPTION = __doc__.split("\n\n")[0]


def main(args=None, prog="perception_node") -> int:
    ros_args = parse_cli(args, prog, DESCRIPTION, SPECS)
    return run_node(PerceptionNode, ros_args)


if __name__ == "__main__":
    raise SystemExit(main())
