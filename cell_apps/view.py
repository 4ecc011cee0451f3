"""``kuka-cell view``: the running cell, or a recorded bag, in a browser (rerun's web viewer, served locally).

It shows both camera images, the goal images, the VAE's reconstruction of each latent beside them, the latent
distance and the reward as plots over time, the episode events as a log, and a 3D scene of the arm, the gripper,
the blocks and the goal drawn from ``tf``. Everything is logged on the ``sim_time`` timeline (the messages'
stamps), so a live run and its bag look the same.

Why rerun: its web viewer is served from the pip package itself (no network, no install beyond PyPI) and
opens in any browser; Foxglove's viewer is a hosted web app or a desktop download, which this install cannot
reach. The recorded bags stay Foxglove-readable (MCAP with schemas; docs/running.md, "Looking at a run").
"""
from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path

import numpy as np
import rclpy
import rerun as rr
import rerun.blueprint as rrb
from kuka_cell_msgs.msg import EpisodeEvent, LatentState, Reward
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Image
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from cell_apps.bag.common import BagError
from cell_apps.bag.play import open_bag
from cell_apps.graph import DATA_PORT, VIEW_PORT, viewer_url
from cell_apps.robot_model import visuals
from cell_apps.view_address import free_port, plain_address, serve_redirect
from cell_base import convert
from cell_base.ros import contract
from cell_base.ros.node import ros_init, split_ros_args
from perception_vae.bundled_models import BUNDLED_VAE

BLOCK_HALF = 0.025  # m: half the edge of a block (kuka_sim.kuka's 0.05 m cubes)
EVENT_NAMES = {EpisodeEvent.EVENT_STARTED: "started", EpisodeEvent.EVENT_SUCCEEDED: "succeeded",
               EpisodeEvent.EVENT_FAILED: "failed", EpisodeEvent.EVENT_TRUNCATED: "truncated"}


def parser(prog: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0].split(": ", 1)[1])
    p.add_argument("--world", choices=("kuka", "reacher"), default="kuka", help="which cameras to show")
    p.add_argument("--vae", type=Path, default=None, help="VAE checkpoint whose decoder draws the reconstructions "
                   "(default: the bundled one of --world; 'none': no reconstructions)")
    p.add_argument("--bag", type=Path, default=None, help="show this recorded bag instead of the live graph")
    p.add_argument("--web-port", type=int, default=VIEW_PORT, help="port of the web viewer")
    p.add_argument("--grpc-port", type=int, default=DATA_PORT, help="port of the data server the viewer reads")
    p.add_argument("--save", type=Path, default=None, help="also write everything shown to this .rrd file")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser (print the address only)")
    p.add_argument("--image-rate", type=float, default=10.0, help="at most this many images per second of sim time "
                   "for each camera and reconstruction, and scene poses (a lockstep run steps faster than a browser "
                   "draws); plots and events show every step")
    return p


def entity(kind: str, camera: str) -> str:
    """The view's entity path of a camera's image: ``kind`` is cameras, reconstruction or goal."""
    return f"{kind}/{camera}"


class Scene:
    """What the view draws, from plain values (no rclpy): one method per kind of message."""

    def __init__(self, world: str, vae: Path | None, recordings: list, image_rate: float = 10.0):
        self.cameras = contract.CAMERAS[world]
        self.image_gap = 1.0 / image_rate if image_rate > 0 else 0.0
        self._shown: dict[str, float] = {}  # entity -> sim time of the last image logged
        self.decoder = _decoder(vae) if vae is not None else None
        self.recordings = recordings  # rerun RecordingStreams: the served one, and a saved one with --save
        self.robot_links: set[str] = set()  # the links drawn from robot_description (none: the arm as lines)
        self._urdf = ""

    def _at(self, t: float) -> None:
        for rec in self.recordings:
            rec.set_time("sim_time", duration=t)

    def _log(self, path: str, item, static: bool = False) -> None:
        for rec in self.recordings:
            rec.log(path, item, static=static)

    def due(self, entity: str, t: float) -> bool:
        """Whether an image of ``entity`` at sim time ``t`` is logged (``image_rate``; a time that went back, a new
        timeline, always is)."""
        last = self._shown.get(entity)
        if last is not None and 0.0 <= t - last < self.image_gap - 1e-6:  # a gap of exactly image_gap counts
            return False
        self._shown[entity] = t
        return True

    def image(self, cam: str, t: float, img: np.ndarray, goal: bool = False) -> None:
        path = entity("goal" if goal else "cameras", cam)
        if goal or self.due(path, t):
            self._at(t)
            self._log(path, rr.Image(img))

    def latent(self, t: float, z: np.ndarray) -> None:
        if self.decoder is None or not self.due("reconstruction", t):
            return
        self._at(t)
        stacked = self.decoder(z)
        for i, cam in enumerate(self.cameras):
            self._log(entity("reconstruction", cam), rr.Image(np.ascontiguousarray(stacked[:, :, 3 * i:3 * i + 3])))

    def reward(self, t: float, distance: float, reward: float) -> None:
        self._at(t)
        self._log("plots/latent_distance", rr.Scalars(distance))
        self._log("plots/reward", rr.Scalars(reward))

    def event(self, t: float, text: str) -> None:
        self._at(t)
        self._log("events", rr.TextLog(text))

    def robot(self, urdf: str) -> None:
        """The robot's meshes and boxes from its URDF (``robot_description``), logged once under
        ``scene/robot/<link>``, where each link's ``tf`` pose then places them. A mesh file missing on this machine
        (a bag from another one) leaves its visual out; with none drawn the arm stays a line through its links."""
        if urdf == self._urdf:
            return
        self._urdf = urdf
        try:
            parts = [v for v in visuals(urdf) if v.mesh is None or v.mesh.is_file()]
        except ValueError:
            return
        for i, v in enumerate(parts):
            path = f"scene/robot/{v.link}/visual_{i}"
            self._log(path, rr.Transform3D(translation=v.position, quaternion=rr.Quaternion(xyzw=v.quaternion),
                                           scale=v.scale), static=True)
            colour = [int(255 * c + 0.5) for c in v.rgba]
            self._log(path, rr.Asset3D(path=v.mesh, albedo_factor=colour) if v.mesh is not None else
                      rr.Boxes3D(half_sizes=[[s / 2 for s in v.box]], colors=[colour], fill_mode="solid"), static=True)
        self.robot_links = {v.link for v in parts}

    def frames(self, t: float, frames: dict[str, tuple]) -> None:
        """``frames``: name -> (position, quaternion xyzw), as ``tf`` gives them (kuka_sim.frames); drawn at the
        image rate, as the cameras are (a free-running cell publishes tf faster than a person can follow)."""
        if not self.due("scene", t):
            return
        self._at(t)
        links = [n for n in frames if n not in ("gripper", "goal") and not n.startswith("block_")]
        drawn = [n for n in links if n in self.robot_links]
        if drawn:
            for n in drawn:
                self._log(f"scene/robot/{n}", rr.Transform3D(translation=frames[n][0],
                                                             quaternion=rr.Quaternion(xyzw=frames[n][1])))
        else:
            chain = [frames[n][0] for n in links if "finger" not in n]
            self._log("scene/arm", rr.LineStrips3D([chain], radii=0.02, colors=[(70, 110, 200)]))
            self._log("scene/links", rr.Points3D([frames[n][0] for n in links], radii=0.025, colors=[(70, 110, 200)]))
        blocks = sorted(n for n in frames if n.startswith("block_"))
        if blocks:
            self._log("scene/blocks", rr.Boxes3D(centers=[frames[n][0] for n in blocks], half_sizes=[[BLOCK_HALF] * 3],
                                              quaternions=[frames[n][1] for n in blocks], colors=[(200, 60, 50)],
                                              fill_mode="solid", labels=blocks))
        for name, colour, radius in (("gripper", (240, 160, 30), 0.02), ("goal", (40, 190, 80), 0.03)):
            if name in frames:
                self._log(f"scene/{name}", rr.Points3D([frames[name][0]], radii=radius, colors=[colour], labels=[name]))


def _decoder(path: Path):
    """z (latent_dim,) -> the stacked reconstruction (H, W, 3 * cameras), uint8."""
    import torch

    from perception_vae.model import load_checkpoint
    model, _, _ = load_checkpoint(path)

    def decode(z: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            x = model.decode(torch.as_tensor(np.asarray(z, np.float32))[None])[0]
        return (x.permute(1, 2, 0).numpy() * 255.0 + 0.5).astype(np.uint8)

    return decode


class Dispatch:
    """Messages of the contract's topics -> :class:`Scene` calls; the same for the live graph and a bag."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.handlers = {contract.TF: (TFMessage, self.tf), contract.REWARD: (Reward, self.reward),
                         contract.ROBOT_DESCRIPTION: (String, lambda m: self.scene.robot(m.data)),
                         contract.LATENT: (LatentState, self.latent), contract.EPISODE_EVENTS: (EpisodeEvent, self.event)}
        for cam in scene.cameras:
            self.handlers[contract.camera_topic(cam)] = (Image, lambda m, c=cam: self.image(c, m, False))
            self.handlers[contract.goal_image_topic(cam)] = (Image, lambda m, c=cam: self.image(c, m, True))

    def image(self, cam: str, msg, goal: bool) -> None:
        try:
            img = convert.image_array(msg)
        except ValueError:
            return  # a malformed image: perception_node counts those; the view shows the next good one
        self.scene.image(cam, convert.from_time(msg.header.stamp), img, goal)

    def latent(self, msg) -> None:
        self.scene.latent(convert.from_time(msg.header.stamp), np.asarray(msg.mean, np.float32))

    def reward(self, msg) -> None:
        self.scene.reward(convert.from_time(msg.header.stamp), msg.distance, msg.reward)

    def event(self, msg) -> None:
        name = EVENT_NAMES.get(msg.event, str(msg.event))
        verdict = "" if msg.event == EpisodeEvent.EVENT_STARTED else f", success {msg.success}"
        self.scene.event(convert.from_time(msg.header.stamp),
                         f"episode {msg.episode_id} {name} at step {msg.steps}{verdict} {msg.reason}".strip())

    def tf(self, msg) -> None:
        if not msg.transforms:
            return
        frames = {t.child_frame_id: ((t.transform.translation.x, t.transform.translation.y, t.transform.translation.z),
                                     (t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
                                      t.transform.rotation.w)) for t in msg.transforms}
        self.scene.frames(convert.from_time(msg.transforms[0].header.stamp), frames)


def subscribe(node: Node, dispatch: Dispatch, wrap=None) -> None:
    """The live graph: one subscription per topic the view draws, with a profile its writer's QoS admits.
    ``wrap(topic, handler)``: the callback to subscribe instead of ``handler`` (bench/view_lag.py times it)."""
    for topic, (msgtype, handler) in dispatch.handlers.items():
        kind = contract.TOPICS[topic][1]  # a latched topic with a queue: every step's reward, not only the last
        profile = contract.LATCHED_QUEUE if kind == "latched" else contract.PROFILES[kind]
        if topic == contract.TF:
            profile = contract.TF_LATEST  # the scene draws the newest poses: older ones are not worth a wait
        node.create_subscription(msgtype, topic, wrap(topic, handler) if wrap else handler, profile)


def replay(bag: Path, dispatch: Dispatch) -> int:
    """Every message of ``bag`` on a topic the view draws, in recorded order; how many."""
    shown = 0
    reader = open_bag(str(bag))
    try:
        wanted = {c.id: dispatch.handlers[_relative(c.topic, dispatch)] for c in reader.connections
                  if _relative(c.topic, dispatch) is not None}
        conns = [c for c in reader.connections if c.id in wanted]
        for conn, _, raw in reader.messages(connections=conns):
            msgtype, handler = wanted[conn.id]
            handler(deserialize_message(bytes(raw), msgtype))
            shown += 1
    finally:
        reader.close()
    return shown


def _relative(topic: str, dispatch: Dispatch) -> str | None:
    """The contract name that ``topic`` (absolute, any namespace) ends with, or None."""
    for name in sorted(dispatch.handlers, key=len, reverse=True):  # goal/<cam>/image_raw before <cam>/image_raw
        if topic.endswith("/" + name):
            return name
    return None


def layout(cameras: tuple[str, ...]):
    """The view's panels: the cameras above their reconstructions and the goal images; the 3D scene, the plots
    and the events beside them."""
    rows = [rrb.Horizontal(*[rrb.Spatial2DView(origin=f"{kind}/{c}", name=f"{kind} {c}") for c in cameras])
            for kind in ("cameras", "reconstruction", "goal")]
    side = rrb.Vertical(rrb.Spatial3DView(origin="scene", name="scene (tf)"),
                        rrb.TimeSeriesView(origin="plots", name="latent distance and reward"),
                        rrb.TextLogView(origin="events", name="episode events"))
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*rows), side), collapse_panels=True)


def serve(o) -> tuple[str, list]:
    """Start the data server and the web viewer: (the view's plain address, which redirects to the viewer reading
    the data server (``cell_apps.view_address``), the recordings to log to). ``--save``
    adds a second recording of the same id that writes the file (a file sink beside the server's stops the
    server's stream)."""
    served = rr.RecordingStream("kuka_cell")
    uri = served.serve_relay(grpc_port=o.grpc_port)
    served.send_blueprint(layout(contract.CAMERAS[o.world]))
    recordings = [served]
    if o.save is not None:
        o.save.parent.mkdir(parents=True, exist_ok=True)
        saved = rr.RecordingStream("kuka_cell", recording_id=served.get_recording_id())
        saved.save(str(o.save))
        recordings.append(saved)
    inner = free_port()  # rerun's viewer; the web port answers with a redirect to it, reading this data server
    serve_redirect(o.web_port, viewer_url(inner, uri))
    rr.serve_web_viewer(web_port=inner, open_browser=not o.no_browser, connect_to=uri)
    return plain_address(o.web_port), recordings



def main(args=None, prog="kuka-cell view") -> int:
    own, ros = split_ros_args(sys.argv[1:] if args is None else list(args))
    o = parser(prog).parse_args(own)
    vae = None if str(o.vae) == "none" else (o.vae or BUNDLED_VAE[o.world])
    if vae is not None and not Path(vae).exists():
        print(f"{prog}: no VAE at {vae} (pass --vae PATH, or --vae none)", file=sys.stderr)
        return 2
    if o.bag is not None:  # a bag that cannot be read is refused before the view opens
        try:
            open_bag(str(o.bag)).close()
        except BagError as exc:
            print(f"{prog}: {exc}", file=sys.stderr)
            return 2
    url, recordings = serve(o)
    dispatch = Dispatch(Scene(o.world, vae, recordings, o.image_rate))
    print(f"{prog}: the view is at {url}", flush=True)
    try:
        if o.bag is not None:
            return _show_bag(o.bag, dispatch, recordings, prog)
        return _live(ros, dispatch, prog)
    finally:
        for rec in recordings:
            rec.flush()
            rec.disconnect()


def _show_bag(bag: Path, dispatch: Dispatch, recordings: list, prog: str) -> int:
    try:
        shown = replay(bag, dispatch)
    except BagError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    for rec in recordings:
        rec.flush()
    print(f"{prog}: {shown} messages of {bag} shown; Ctrl-C ends the view", flush=True)
    return _wait()


def _wait() -> int:
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        pass
    return 0


def _live(ros: list[str], dispatch: Dispatch, prog: str) -> int:
    ros_init(args=[prog] + ros)
    node = Node("view_node")
    subscribe(node, dispatch)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
