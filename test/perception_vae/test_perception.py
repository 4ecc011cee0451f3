"""perception: stamp pairing (pure), and perception_node in-process over real DDS with a tiny checkpoint."""
from __future__ import annotations

import numpy as np
import pytest
from helpers import spin_until
from rclpy.parameter import Parameter

from perception_vae.core import Pairing, reward


def _img(v, size=32):
    return np.full((size, size, 3), v, np.uint8)


def test_pairing_by_exact_stamp_bounded_and_never_stale():
    p = Pairing(("a", "b"), capacity=2)
    assert p.add("a", (1, 0), _img(1)) is None
    obs = p.add("b", (1, 0), _img(2))
    assert obs.shape == (32, 32, 6) and obs[0, 0, 0] == 1 and obs[0, 0, 3] == 2
    assert p.add("b", (1, 0), _img(3)) is None and p.dropped["duplicate"] == 1  # a re-send of the last pair
    assert p.add("a", (0, 5), _img(3)) is None and p.dropped["stale"] == 1  # older than the last pair: stale
    for k in range(2, 6):  # four stamps with one camera only: capacity 2 keeps the newest two
        p.add("a", (k, 0), _img(k))
    assert p.dropped["unpaired"] == 2 and len(p.pending) == 2
    assert p.add("b", (5, 0), _img(9)) is not None
    assert p.dropped["unpaired"] == 3 and not p.pending  # stamp 4 can never complete now
    assert reward(np.ones(3), np.ones(3)) == (0.0, 0.0)
    r, d = reward(np.array([3.0, 0.0]), np.array([0.0, 4.0]))
    assert d == pytest.approx(5.0) and r == pytest.approx(-25.0)


def test_stamps_that_jump_back_start_a_new_timeline_not_a_stale_flood():
    p = Pairing(("a", "b"))
    for sec in (10, 11):
        p.add("a", (sec, 0), _img(1))
        assert p.add("b", (sec, 0), _img(2)) is not None
    assert p.add("a", (10, 600_000_000), _img(1)) is None and p.dropped["stale"] == 1  # within a second: stale
    assert p.timelines == 1
    p.add("a", (1, 0), _img(1))  # a restarted simulator's clock: ten seconds back
    assert p.timelines == 2 and p.add("b", (1, 0), _img(2)) is not None and p.dropped["stale"] == 1
    p.add("a", (2**31 - 10, 0), _img(1))  # a stamp far in the future does not lock out the real ones
    assert p.add("b", (2**31 - 10, 0), _img(2)) is not None
    p.add("a", (2, 0), _img(1))
    assert p.timelines == 3 and p.add("b", (2, 0), _img(2)) is not None
    never = Pairing(("a",), new_timeline_s=float("inf"))  # a pairing that never starts afresh
    never.add("a", (10, 0), _img(1))
    assert never.add("a", (1, 0), _img(1)) is None and never.dropped["stale"] == 1 and never.timelines == 1


@pytest.fixture(scope="module")
def tiny_vae(tmp_path_factory):
    import torch

    from perception_vae.model import ActionVAE, StateVAE, VAEConfig, save_checkpoint
    torch.manual_seed(0)
    c = VAEConfig(image_size=32, in_channels=6, latent_dim=8, channels=(8, 16), action_dim=4, action_hidden=8)
    path = tmp_path_factory.mktemp("vae") / "tiny.pt"
    save_checkpoint(path, StateVAE(c).eval(), ActionVAE(c).eval())
    return path


def test_onnxruntime_engine_gives_the_torch_latents_and_caches_its_export(tiny_vae, tmp_path, monkeypatch):
    import torch

    from perception_vae.core import Encoder
    monkeypatch.setenv("KUKA_CELL_CACHE", str(tmp_path / "cache"))
    obs = np.random.default_rng(0).integers(0, 256, (5, 32, 32, 6), dtype=np.uint8)
    ref = Encoder(tiny_vae, engine="torch")
    ort = Encoder(tiny_vae)  # auto: onnxruntime on the CPU (it is a pinned dependency)
    assert (ref.engine, ort.engine) == ("torch", "onnxruntime") and ort.model_id == ref.model_id
    with torch.inference_mode():
        direct = ref.model.encode_mean(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(ref.encode_batch(obs), direct, rtol=0, atol=0)
    np.testing.assert_allclose(ort.encode_batch(obs), direct, rtol=0, atol=1e-5)
    np.testing.assert_allclose(ort.encode(obs[2]), direct[2], rtol=0, atol=1e-5)
    assert ort.encode_batch(obs[:0]).shape == (0, 8)
    exported = sorted((tmp_path / "cache" / "onnx").glob(f"encoder-{ort.model_id}-32x6-*-torch*.onnx"))
    assert [f.name.split("-")[3] for f in exported] == ["part0", "part1", "parts", "rest"]  # the split first layer
    stamps = [f.stat().st_mtime_ns for f in exported]
    np.testing.assert_array_equal(Encoder(tiny_vae, engine="onnxruntime").encode_batch(obs), ort.encode_batch(obs))
    assert [f.stat().st_mtime_ns for f in exported] == stamps  # the second encoder read the export, not made it
    with pytest.raises(ValueError, match="engine must be one of"):
        Encoder(tiny_vae, engine="tensorrt")
    with pytest.raises(ValueError, match="runs on the cpu"):
        Encoder(tiny_vae, engine="onnxruntime", device="cuda")
    with pytest.raises(ValueError, match="does not fit the model"):
        ort.encode(obs[0, :16])


def test_a_damaged_cached_export_is_exported_again_not_fatal(tiny_vae, tmp_path, monkeypatch):
    """A truncated (or foreign) file in the ONNX cache: the encoder warns, exports the checkpoint again, replaces the
    file and gives the latents it gave before."""
    from perception_vae.core import Encoder
    monkeypatch.setenv("KUKA_CELL_CACHE", str(tmp_path / "cache"))
    obs = np.random.default_rng(2).integers(0, 256, (2, 32, 32, 6), dtype=np.uint8)
    before = Encoder(tiny_vae).encode_batch(obs)
    rest = next((tmp_path / "cache" / "onnx").glob("encoder-*-rest-*.onnx"))
    good = rest.read_bytes()
    rest.write_bytes(good[: len(good) // 3])
    with pytest.warns(RuntimeWarning, match="did not load .* exporting it again"):
        again = Encoder(tiny_vae)
    np.testing.assert_array_equal(again.encode_batch(obs), before)
    assert rest.read_bytes() == good  # the cache holds a whole export again


def test_the_parts_of_each_camera_give_the_observations_latent_bitwise(tiny_vae, tmp_path, monkeypatch):
    """perception_node encodes by camera parts (each made when its image arrives); in-process code encodes stacked
    observations. Both must give the same latent to the bit (graph and in-process runs stay identical), on both
    engines, and the split must match torch's unsplit model."""
    from perception_vae.core import Encoder
    monkeypatch.setenv("KUKA_CELL_CACHE", str(tmp_path / "cache"))
    obs = np.random.default_rng(1).integers(0, 256, (3, 32, 32, 6), dtype=np.uint8)
    for engine in ("onnxruntime", "torch"):
        enc = Encoder(tiny_vae, engine=engine)
        assert enc.cameras == 2 and enc.split == (engine == "onnxruntime")
        for k in range(3):
            parts = [enc.part(i, np.ascontiguousarray(obs[k, ..., 3 * i:3 * i + 3])) for i in (1, 0)][::-1]
            np.testing.assert_array_equal(enc.combine(parts), enc.encode(obs[k]))
    ref = Encoder(tiny_vae, engine="torch")
    np.testing.assert_allclose(enc.encode_batch(obs), ref.encode_batch(obs), rtol=0, atol=1e-5)
    enc = Encoder(tiny_vae)
    with pytest.raises(ValueError, match=r"does not fit the model \(\(32, 32, 3\) uint8 per camera\)"):
        enc.part(0, obs[0, :16, :, :3])
    with pytest.raises(ValueError, match="per camera"):
        enc.part(0, obs[0])  # a stacked observation is not one camera's image
    with pytest.raises(IndexError, match="camera index 2"):
        enc.part(2, np.ascontiguousarray(obs[0, ..., :3]))
    with pytest.raises(ValueError, match="1 parts for a model of 2 cameras"):
        enc.combine([enc.part(0, np.ascontiguousarray(obs[0, ..., :3]))])


class Cameras:
    """Publishes camera pairs as sim_node does, records latent and reward."""

    def __init__(self, context, ns):
        from kuka_cell_msgs.msg import LatentState, Reward
        from rclpy.node import Node
        from sensor_msgs.msg import Image

        from cell_base.ros import contract
        self.node = Node("cams", context=context, namespace=ns)
        self.pubs = {c: self.node.create_publisher(Image, contract.camera_topic(c), contract.SENSOR)
                     for c in contract.KUKA_CAMERAS}
        self.goal = {c: self.node.create_publisher(Image, contract.goal_image_topic(c), contract.LATCHED)
                     for c in contract.KUKA_CAMERAS}
        self.latents, self.rewards, self.goal_latents = [], [], []
        self.node.create_subscription(LatentState, contract.LATENT, self.latents.append, contract.RELIABLE)
        self.node.create_subscription(LatentState, contract.GOAL_LATENT, self.goal_latents.append, contract.LATCHED)
        self.node.create_subscription(Reward, contract.REWARD, self.rewards.append, contract.RELIABLE)

    def send(self, sec, images, goal=False, size=32, nanosec=0):
        from builtin_interfaces.msg import Time

        from cell_base import convert
        for cam, v in zip(self.pubs, images):
            msg = convert.image_msg(_img(v, size), Time(sec=sec, nanosec=nanosec), f"{cam}_optical")
            (self.goal if goal else self.pubs)[cam].publish(msg)


def test_node_publishes_one_latent_and_reward_per_pair_with_its_stamp(ros, tiny_vae):
    executor = ros[1]
    node, cams = _perception(ros, tiny_vae, "/perc")
    cams.send(1, (10, 20))
    assert spin_until(executor, lambda: len(cams.latents) == 1, 10.0)
    lat = cams.latents[0]
    assert lat.header.stamp.sec == 1 and len(lat.mean) == 8 and lat.model_id == node.encoder.model_id
    assert cams.rewards == [] and node.counts["no_goal"] == 1  # no goal yet: no reward
    cams.send(2, (10, 20), goal=True)  # the first goal: the waiting observation (stamp 1) gets its reward now
    assert spin_until(executor, lambda: node.z_goal is not None and len(cams.rewards) == 1, 10.0)
    assert cams.rewards[0].header.stamp.sec == 1 and cams.rewards[0].reward == 0.0  # the same images as the goal
    assert spin_until(executor, lambda: len(cams.goal_latents) == 1, 10.0)  # the goal's latent, for goal-conditioned
    g = cams.goal_latents[0]
    assert g.header.stamp.sec == 2 and g.model_id == node.encoder.model_id
    np.testing.assert_array_equal(np.asarray(g.mean), node.z_goal)
    cams.send(3, (10, 20))  # the goal itself: reward 0
    assert spin_until(executor, lambda: len(cams.rewards) == 2, 10.0)
    assert cams.rewards[1].header.stamp.sec == 3 and cams.rewards[1].reward == 0.0
    np.testing.assert_array_equal(np.asarray(cams.latents[1].mean), node.z_goal)
    cams.send(4, (200, 30))
    assert spin_until(executor, lambda: len(cams.rewards) == 3, 10.0)
    assert cams.rewards[2].reward < 0 and cams.rewards[2].distance > 0
    assert cams.rewards[2].reward == pytest.approx(-cams.rewards[2].distance ** 2)
    assert len(cams.latents) == 3 and len(cams.rewards) == 3  # exactly one of each per observation


def test_bad_images_are_counted_and_never_published(ros, tiny_vae):
    from cell_base import convert
    executor = ros[1]
    node, cams = _perception(ros, tiny_vae, "/bad")
    cams.send(1, (10, 20), size=64)  # does not fit the 32x32 checkpoint
    assert spin_until(executor, lambda: node.counts["mismatch"] == 1, 10.0)
    from builtin_interfaces.msg import Time

    bad = convert.image_msg(_img(5), Time(sec=2), "camera_xz_optical")
    bad.data = bytes(bad.data)[:-7]  # truncated
    cams.pubs["camera_xz"].publish(bad)
    assert spin_until(executor, lambda: node.counts["malformed"] == 1, 10.0)
    cams.send(3, (10, 20))
    assert spin_until(executor, lambda: len(cams.latents) == 1, 10.0)
    assert cams.latents[0].header.stamp.sec == 3  # only the good pair
    cams.pubs["camera_yz"].publish(convert.image_msg(_img(1), Time(sec=2), "camera_yz_optical"))  # older than 3
    assert spin_until(executor, lambda: node.pairing.dropped["stale"] >= 1, 10.0)
    assert len(cams.latents) == 1


def test_a_checkpoint_for_another_camera_layout_is_refused_at_start_up(ros, tmp_path):
    import torch

    from perception_vae.model import StateVAE, VAEConfig, save_checkpoint
    from perception_vae.ros.perception_node import PerceptionNode
    torch.manual_seed(0)
    path = tmp_path / "v12.pt"
    save_checkpoint(path, StateVAE(VAEConfig(kind="vanilla", image_size=32, in_channels=12, latent_dim=4, channels=(8,))))
    with pytest.raises(ValueError, match="takes 12 channels"):
        PerceptionNode(context=ros[0], parameter_overrides=[Parameter("checkpoint", value=str(path))])
    with pytest.raises(ValueError, match="no checkpoint at"):
        PerceptionNode(context=ros[0], parameter_overrides=[Parameter("checkpoint", value=str(tmp_path / "none.pt"))])


def test_observations_without_goal_images_say_so_once_until_the_goal_comes(ros, tiny_vae, monkeypatch):
    """Encoding goes on without a goal, so it does not end the 'no_goal' burst: one line, not one per step."""
    executor = ros[1]
    node, cams = _perception(ros, tiny_vae, "/nogoal")
    said = []
    monkeypatch.setattr(node.get_logger(), "info", lambda msg, **kw: said.append(msg))
    for sec in (1, 2, 3):
        cams.send(sec, (10, 20))
        assert spin_until(executor, lambda n=sec: len(cams.latents) == n, 10.0)
    assert node.counts["no_goal"] == 3 and sum("no goal images yet" in m for m in said) == 1
    cams.send(4, (10, 20), goal=True)
    assert spin_until(executor, lambda: node.z_goal is not None, 10.0)
    assert any("3 'no_goal' problems in that burst" in m for m in said), said


def _spy(monkeypatch, publisher) -> list:
    """Every message ``publisher`` publishes from now on (the node's own publisher: no delivery, no wait)."""
    sent = []
    real = publisher.publish
    monkeypatch.setattr(publisher, "publish", lambda msg: (sent.append(msg), real(msg))[1])
    return sent


def _perception(ros, tiny_vae, ns):
    """(perception_node, Cameras) in ``ns``, the cameras and the latent and reward topics connected."""
    from perception_vae.ros.perception_node import PerceptionNode
    context, executor = ros
    node = PerceptionNode(context=context, namespace=ns,
                          parameter_overrides=[Parameter("checkpoint", value=str(tiny_vae))])
    cams = Cameras(context, ns)
    for n in (node, cams.node):
        executor.add_node(n)
    assert spin_until(executor, lambda: all(p.get_subscription_count() > 0 for p in cams.pubs.values())
                      and node.pub_reward.get_subscription_count() > 0 and node.pub_latent.get_subscription_count() > 0)
    return node, cams


def _state_at(executor, node, state_pub, nanosec: int, step: int) -> None:
    """Publish the cell_state of ``step`` stamped 0.``nanosec`` s; wait until perception_node has its step."""
    from builtin_interfaces.msg import Time
    from kuka_cell_msgs.msg import CellState

    state_pub.publish(CellState(step=step, header=type(CellState().header)(stamp=Time(sec=0, nanosec=nanosec))))
    assert spin_until(executor, lambda: (0, nanosec) in node.steps, 10.0)


def _perception_with_states(ros, tiny_vae, ns):
    """:func:`_perception` and a cell_state publisher, connected too."""
    from kuka_cell_msgs.msg import CellState

    from cell_base.ros import contract
    node, cams = _perception(ros, tiny_vae, ns)
    state_pub = cams.node.create_publisher(CellState, contract.CELL_STATE, contract.LATCHED)
    assert spin_until(ros[1], lambda: state_pub.get_subscription_count() > 0)
    return node, cams, state_pub


def test_images_before_their_cell_state_wait_for_its_step(ros, tiny_vae, monkeypatch):
    from builtin_interfaces.msg import Time
    from kuka_cell_msgs.msg import CellState

    executor = ros[1]
    node, cams, state_pub = _perception_with_states(ros, tiny_vae, "/order")
    latents = _spy(monkeypatch, node.pub_latent)
    cams.send(5, (10, 20))  # the images first ...
    assert spin_until(executor, lambda: node.pairing.last == (5, 0), 10.0)  # paired and encoded
    assert latents == [] and cams.latents == []  # ... wait for their step
    state_pub.publish(CellState(step=7, header=type(CellState().header)(stamp=Time(sec=5))))
    assert spin_until(executor, lambda: len(cams.latents) == 1, 10.0)
    assert cams.latents[0].step == 7 and cams.latents[0].header.stamp.sec == 5
    cams.send(6, (1, 2))  # no cell_state for 6, then a newer pair: 6 goes out with step 0 rather than never
    cams.send(8, (3, 4))
    assert spin_until(executor, lambda: len(cams.latents) == 2, 10.0)
    assert cams.latents[1].header.stamp.sec == 6 and cams.latents[1].step == 0


def test_an_episodes_first_reward_waits_for_its_own_goal_images(ros, tiny_vae, monkeypatch):
    """sim_node stamps a new episode's goal images with its step 1: images of step 1 that arrive before them
    get their reward against that goal (not the last episode's) once it comes; a newer observation releases
    a reward still waiting, with the goal there is."""
    from builtin_interfaces.msg import Time
    from kuka_cell_msgs.msg import CellState

    executor = ros[1]
    node, cams, state_pub = _perception_with_states(ros, tiny_vae, "/ep")

    def step(sec, k):
        state_pub.publish(CellState(step=k, header=type(CellState().header)(stamp=Time(sec=sec))))
        assert spin_until(executor, lambda: (sec, 0) in node.steps, 10.0)

    cams.send(1, (10, 20), goal=True)  # episode 1's goal, then its step 1: the goal itself, reward 0
    assert spin_until(executor, lambda: node.goal_stamp == (1, 0), 10.0)
    step(1, 1)
    cams.send(1, (10, 20))
    assert spin_until(executor, lambda: len(cams.rewards) == 1, 10.0) and cams.rewards[0].reward == 0.0
    step(5, 1)  # episode 2: its step 1's images come before its goal images (the same images as that goal)
    rewards = _spy(monkeypatch, node.pub_reward)
    cams.send(5, (200, 30))
    assert spin_until(executor, lambda: len(cams.latents) == 2, 10.0)  # the latent goes out at once ...
    assert rewards == [] and len(cams.rewards) == 1  # ... the reward waits for the episode's goal
    cams.send(5, (200, 30), goal=True)
    assert spin_until(executor, lambda: len(cams.rewards) == 2, 10.0)
    assert cams.rewards[1].header.stamp.sec == 5 and cams.rewards[1].reward == 0.0  # against its own goal
    step(9, 1)  # episode 3 never gets goal images: its step 2 releases step 1's reward, with the goal there is
    cams.send(9, (10, 20))
    assert spin_until(executor, lambda: len(cams.latents) == 3, 10.0)
    step(10, 2)
    cams.send(10, (10, 20))
    assert spin_until(executor, lambda: len(cams.rewards) == 4, 10.0)
    assert [r.header.stamp.sec for r in cams.rewards] == [1, 5, 9, 10] and cams.rewards[2].reward < 0


def test_a_restarted_simulators_clock_starts_a_new_timeline(ros, tiny_vae):
    """A simulator restarted under a running perception_node stamps from 0 again: its images are encoded (not
    dropped as stale), and its rewards use its own goal images, not the old run's goal."""
    executor = ros[1]
    node, cams = _perception(ros, tiny_vae, "/restart")
    cams.send(20, (10, 20), goal=True)
    assert spin_until(executor, lambda: node.goal_stamp == (20, 0), 10.0)
    cams.send(20, (10, 20))
    assert spin_until(executor, lambda: len(cams.rewards) == 1, 10.0)
    cams.send(1, (200, 30))  # the restarted run's first images, before its goal images
    assert spin_until(executor, lambda: len(cams.latents) == 2, 10.0)
    assert cams.latents[1].header.stamp.sec == 1 and node.counts["new_timeline"] == 1
    assert node.counts["unpaired"] == 0 and node.z_goal is None  # not stale; the old run's goal is gone
    assert len(cams.rewards) == 1
    cams.send(1, (200, 30), goal=True)  # its goal: the waiting observation is rewarded against it
    assert spin_until(executor, lambda: len(cams.rewards) == 2, 10.0)
    assert cams.rewards[1].header.stamp.sec == 1 and cams.rewards[1].reward == 0.0
    cams.send(2, (10, 20))
    assert spin_until(executor, lambda: len(cams.rewards) == 3, 10.0) and cams.rewards[2].reward < 0


def test_a_restart_within_a_second_shows_in_cell_state_and_a_future_stamp_keeps_the_steps(ros, tiny_vae):
    """A simulator restarted 0.5 s into its run stamps from 0 again: its cell_state going back starts the new
    timeline (its images and goal are not stale). Then one pair stamped far in the future: the next real pair
    still gets the step its cell_state gave it."""

    executor = ros[1]
    node, cams, state_pub = _perception_with_states(ros, tiny_vae, "/soon")
    ms = 1_000_000

    def step(nanosec, k):
        _state_at(executor, node, state_pub, nanosec, k)

    def observe(nanosec, images, k):
        cams.send(0, images, nanosec=nanosec)
        assert spin_until(executor, lambda: len(cams.latents) == k, 10.0), node.counts
        assert cams.latents[-1].header.stamp.nanosec == nanosec

    cams.send(0, (10, 20), goal=True, nanosec=100 * ms)
    step(100 * ms, 1)
    observe(100 * ms, (10, 20), 1)
    step(500 * ms, 5)
    observe(500 * ms, (30, 40), 2)
    cams.send(0, (200, 30), goal=True)  # the restarted simulator: its goal, its step 1, its images, at 0 s
    assert spin_until(executor, lambda: node.goal_stamp == (0, 0), 10.0)
    step(0, 1)
    observe(0, (200, 30), 3)
    assert cams.latents[-1].step == 1 and node.counts["new_timeline"] == 2  # the goal's and cell_state's
    assert spin_until(executor, lambda: len(cams.rewards) == 3, 10.0) and cams.rewards[-1].reward == 0.0
    step(10 * ms, 2)
    cams.send(2**31 - 10, (50, 60))  # far in the future: encoded, and waiting for a cell_state that never comes
    assert spin_until(executor, lambda: node.pairing.last == (2**31 - 10, 0), 10.0)
    observe(10 * ms, (70, 80), 4)
    assert cams.latents[-1].step == 2 and node.counts["new_timeline"] == 3
    assert spin_until(executor, lambda: len(cams.rewards) == 4, 10.0) and cams.rewards[-1].reward < 0


def test_a_restarted_simulators_images_before_its_cell_state_are_encoded_once_it_comes(ros, tiny_vae):
    """A simulator restarted 0.5 s into its run: its first images reach perception before its first cell_state
    (discovery of its latched writer can take seconds on a loaded machine), so they look stale and are dropped;
    once the cell_state shows the new timeline, those images are paired again, not waited for forever."""

    executor = ros[1]
    node, cams, state_pub = _perception_with_states(ros, tiny_vae, "/late_state")
    ms = 1_000_000

    def step(nanosec, k):
        _state_at(executor, node, state_pub, nanosec, k)

    for n, (k, nanosec) in enumerate(((1, 100 * ms), (5, 500 * ms)), 1):
        step(nanosec, k)
        cams.send(0, (10 * k, 20), nanosec=nanosec)
        assert spin_until(executor, lambda n=n: len(cams.latents) == n, 10.0), node.counts
    cams.send(0, (200, 30), nanosec=40 * ms)  # the restarted simulator's step 1, before its cell_state
    assert spin_until(executor, lambda: node.counts["unpaired"] == 2, 10.0)  # both images, as stale
    assert len(cams.latents) == 2
    step(40 * ms, 1)
    assert spin_until(executor, lambda: len(cams.latents) == 3, 10.0), node.counts
    assert cams.latents[-1].header.stamp.nanosec == 40 * ms and cams.latents[-1].step == 1


def test_stack_channels_is_a_channel_concatenation_into_a_new_array():
    from cell_base.images import stack_channels
    rng = np.random.default_rng(5)
    cases = [[rng.integers(0, 256, (128, 128, 3), dtype=np.uint8) for _ in range(2)],
             [rng.integers(0, 256, (32, 48, 3), dtype=np.uint8)],
             [rng.integers(0, 256, (8, 8, 6), dtype=np.uint8) for _ in range(3)],
             [rng.integers(0, 256, (8, 8, 3), dtype=np.uint8), rng.integers(0, 256, (8, 8, 1), dtype=np.uint8)],
             [rng.random((4, 4, 3)), rng.random((4, 4, 3))],
             [rng.integers(0, 256, (8, 16, 3), dtype=np.uint8)[:, ::2], rng.integers(0, 256, (8, 8, 3), dtype=np.uint8)]]
    for images in cases:
        out = stack_channels(images)
        ref = np.concatenate(images, axis=2)
        assert out.dtype == ref.dtype and out.shape == ref.shape and np.array_equal(out, ref)
        assert not any(np.shares_memory(out, x) for x in images)


def test_a_huge_image_pair_gets_a_log_line_from_a_perception_process(ros, tiny_vae):
    """``kuka-cell perception`` as its own process, sent 1024x1024 pairs (3 MB each, best effort): they do not
    fit the checkpoint, or the transport loses them, and the node says which (not silence)."""
    import subprocess
    import sys
    from pathlib import Path

    context, executor = ros
    proc = subprocess.Popen([str(Path(sys.executable).parent / "kuka-cell"), "perception", "--ros-args", "-p",
                             f"checkpoint:={tiny_vae}", "-r", "__ns:=/huge"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        cams = Cameras(context, "/huge")
        executor.add_node(cams.node)
        assert spin_until(executor, lambda: all(p.get_subscription_count() > 0 for p in cams.pubs.values()), 60.0)
        for k in range(5):
            cams.send(k + 1, (10, 20), size=1024)
            spin_until(executor, lambda: False, 0.2)  # paced: one 3 MB pair at a time
    finally:
        proc.terminate()
        log = proc.communicate(timeout=30)[0]
    # each pair either arrives (and does not fit) or is lost on the way: either way the node says so
    assert "(1024, 1024, 3) does not fit the model" in log or "were lost on the way" in log, log
    assert cams.latents == []


def test_a_bgr8_pair_gives_the_latent_of_the_same_rgb8_pair(ros, tiny_vae):
    """The contract: rgb8, and bgr8 (many cameras' default) taken and turned to RGB, not encoded as it is."""
    from builtin_interfaces.msg import Time

    from cell_base import convert
    executor = ros[1]
    node, cams = _perception(ros, tiny_vae, "/bgr")
    rgb = np.random.default_rng(5).integers(0, 256, (32, 32, 3), dtype=np.uint8)
    for sec, encoding in ((1, "rgb8"), (2, "bgr8")):
        for cam, pub in cams.pubs.items():
            msg = convert.image_msg(rgb if encoding == "rgb8" else np.ascontiguousarray(rgb[..., ::-1]),
                                    Time(sec=sec), f"{cam}_optical")
            msg.encoding = encoding
            pub.publish(msg)
        assert spin_until(executor, lambda sec=sec: len(cams.latents) == sec, 10.0)
    np.testing.assert_array_equal(cams.latents[0].mean, cams.latents[1].mean)
