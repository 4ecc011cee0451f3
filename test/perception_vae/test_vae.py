"""perception_vae models: the losses are the formulas, training lowers them, checkpoints round-trip and refuse misfits."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from perception_vae.model import (
    ActionVAE,
    CheckpointError,
    StateVAE,
    VAEConfig,
    action_state_loss,
    action_vae_loss,
    cosine_matrix,
    kl_normal,
    load_checkpoint,
    parameter_count,
    reconstruction,
    save_checkpoint,
    vanilla_loss,
)

TINY = dict(image_size=32, in_channels=6, latent_dim=8, channels=(8, 16, 16), action_dim=4, action_hidden=16)


def test_reconstruction_and_kl_are_the_formulas():
    obs = torch.tensor([[[[0, 255]]], [[[51, 102]]]], dtype=torch.uint8)  # (B=2, H=1, W=1, C=2)
    x_hat = torch.tensor([[[[0.5]], [[0.5]]], [[[0.2]], [[0.4]]]])  # (B, C, H, W)
    # image 1: (0.5-0)^2 + (0.5-1)^2 = 0.5; image 2: (0.2-0.2)^2 + (0.4-0.4)^2 = 0 -> mean 0.25
    assert reconstruction(x_hat, obs).item() == pytest.approx(0.25)
    mu, logvar = torch.tensor([[1.0, 0.0]]), torch.tensor([[0.0, np.log(2.0)]])
    # 0.5 * [(1 + 1 - 1 - 0) + (0 + 2 - 1 - ln 2)]
    assert kl_normal(mu, logvar).item() == pytest.approx(0.5 * (1.0 + 1.0 - np.log(2.0)))


def test_action_vae_loss_is_eq_4_5():
    torch.manual_seed(0)
    g = ActionVAE(VAEConfig(**TINY)).eval()  # eval: h is the mean, so the loss is computable by hand
    a = torch.tensor([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [-1.0, 0, 0, 0]])
    out = action_vae_loss(g, a)
    a_hat, h, _ = g(a)
    rec = ((a_hat - a) ** 2).sum(1).mean()
    ca = np.array([[1, 0, -1], [0, 1, 0], [-1, 0, 1]], dtype=np.float64)
    hn = h.detach().numpy() / np.linalg.norm(h.detach().numpy(), axis=1, keepdims=True)
    angle = np.abs(ca - hn @ hn.T).mean()
    assert out["recon"].item() == pytest.approx(rec.item(), rel=1e-6)
    assert out["angle"].item() == pytest.approx(angle, rel=1e-5)
    np.testing.assert_allclose(cosine_matrix(a).numpy(), ca, atol=1e-6)


def test_action_state_loss_is_eq_4_6_on_the_means():
    torch.manual_seed(1)
    c = VAEConfig(**TINY, action_weight=2.0, beta_action_kl=0.0)
    model, g = StateVAE(c).eval(), ActionVAE(c).eval()
    obs = torch.randint(0, 256, (3, 32, 32, 6), dtype=torch.uint8)
    nxt = torch.randint(0, 256, (3, 32, 32, 6), dtype=torch.uint8)
    a = torch.randn(3, 4)
    out = action_state_loss(model, g, obs, a, nxt)
    mu_t, mu_n = model.encode(obs)[0], model.encode(nxt)[0]
    h = g.encode(a)[0]
    latent = ((mu_n - (mu_t + h)) ** 2).sum(1).mean()
    rec = reconstruction(model.decode(torch.cat([mu_t, mu_n])), torch.cat([obs, nxt]))
    assert out["latent"].item() == pytest.approx(latent.item(), rel=1e-5)
    assert out["loss"].item() == pytest.approx(rec.item() + 2.0 * latent.item(), rel=1e-5)


def test_a_few_training_steps_lower_both_losses():
    torch.manual_seed(2)
    c = VAEConfig(**TINY, kind="vanilla")
    model = StateVAE(c)
    colours = torch.randint(0, 256, (16, 1, 1, 6), dtype=torch.uint8)
    obs = colours.expand(16, 32, 32, 6).contiguous()  # learnable images: one colour per channel each
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = vanilla_loss(model, obs)["loss"].item()
    for _ in range(60):
        opt.zero_grad()
        loss = vanilla_loss(model, obs)["loss"]
        loss.backward()
        opt.step()
    assert loss.item() < 0.85 * first
    g = ActionVAE(VAEConfig(**TINY))
    opt = torch.optim.Adam(g.parameters(), lr=3e-3)
    a = torch.randn(32, 4)
    first = action_vae_loss(g, a)["loss"].item()
    for _ in range(150):
        opt.zero_grad()
        loss = action_vae_loss(g, a)["loss"]
        loss.backward()
        opt.step()
    assert loss.item() < 0.6 * first


def test_checkpoint_round_trip_and_clear_refusals(tmp_path):
    c = VAEConfig(**TINY)
    model, g = StateVAE(c).eval(), ActionVAE(c).eval()
    path = tmp_path / "m.pt"
    save_checkpoint(path, model, g, extra={"steps": 3})
    m2, g2, extra = load_checkpoint(path)
    obs = torch.randint(0, 256, (2, 32, 32, 6), dtype=torch.uint8)
    torch.testing.assert_close(m2.encode(obs)[0], model.encode(obs)[0])
    assert torch.equal(m2.encode_mean(obs), m2.encode(obs)[0])  # the mean-only path perception uses
    assert g2 is not None and extra == {"steps": 3} and m2.config == c
    with pytest.raises(CheckpointError, match="is a 'action' VAE; a 'vanilla' one is needed"):
        load_checkpoint(path, kind="vanilla")
    with pytest.raises(CheckpointError, match="takes 6 channels"):
        load_checkpoint(path, in_channels=3)
    with pytest.raises(CheckpointError, match="no checkpoint at"):
        load_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")
    blob = torch.load(path, weights_only=True)
    torch.save({**blob, "version": 99}, tmp_path / "v.pt")
    with pytest.raises(CheckpointError, match="version 99"):
        load_checkpoint(tmp_path / "v.pt")
    torch.save({**blob, "config": {**blob["config"], "latent_dim": 9}}, tmp_path / "s.pt")
    with pytest.raises(CheckpointError, match="do not fit its config"):
        load_checkpoint(tmp_path / "s.pt")
    blob.pop("action_state")
    torch.save(blob, tmp_path / "a.pt")
    with pytest.raises(CheckpointError, match="without its action VAE"):
        load_checkpoint(tmp_path / "a.pt")


def test_default_is_much_smaller_than_the_plain_architecture():
    default = StateVAE(VAEConfig())
    plain = StateVAE(VAEConfig(channels=(32, 64, 128, 256)))
    assert parameter_count(plain) > 10_000_000 > 3_000_000 > parameter_count(default)
    with pytest.raises(ValueError, match="multiple of"):
        VAEConfig(image_size=100)


def test_collect_is_deterministic_sharded_and_streams(tmp_path):
    import json

    from perception_vae.data import TripleShards, collect, dataset_files, split_episodes
    a = collect(tmp_path / "a", "kuka", episodes=3, steps=3, seed=4, shard_size=4, image_size=32, progress=False)
    collect(tmp_path / "b", "kuka", episodes=3, steps=3, seed=4, shard_size=4, image_size=32, progress=False)
    assert a["triples"] == 9 and [s["triples"] for s in a["shards"]] == [4, 4, 1]
    for s in a["shards"]:
        assert (tmp_path / "a" / s["file"]).read_bytes() == (tmp_path / "b" / s["file"]).read_bytes()
    assert json.loads((tmp_path / "a" / "index.json").read_text())["seed"] == 4
    assert json.loads((tmp_path / "a" / "index.json").read_text())["grasp_point"] == "fingers"  # the default
    link = collect(tmp_path / "l", "kuka", episodes=3, steps=3, seed=4, shard_size=4, image_size=32, progress=False,
                   grasp_point="link")  # the first default: the same episodes, the arm 2.4 cm aside
    assert link["grasp_point"] == "link"
    assert (tmp_path / "l" / link["shards"][0]["file"]).read_bytes() != (tmp_path / "a" / a["shards"][0]["file"]).read_bytes()
    files = dataset_files(tmp_path / "a")
    with np.load(files[0]) as z:
        assert z["obs"].dtype == np.uint8 and z["obs"].shape[1:] == (32, 32, 6) and z["actions"].shape[1] == 4
        assert not np.array_equal(z["obs"][0], z["next_obs"][0])
    held = split_episodes(files, 0.34, seed=0)
    assert len(held) == 1
    train = list(TripleShards(files, batch_size=2, episodes=held, exclude=True))
    assert train and all(o.shape == (2, 32, 32, 6) for o, _, _ in train)
    with pytest.raises(FileExistsError):
        collect(tmp_path / "a", "kuka", episodes=1, steps=1, progress=False)
    r = collect(tmp_path / "r", "reacher", episodes=2, steps=2, seed=1, image_size=32, policy="unit", progress=False)
    with np.load(tmp_path / "r" / r["shards"][0]["file"]) as z:
        assert z["obs"].shape[1:] == (32, 32, 3) and np.count_nonzero(z["actions"][0]) == 1  # a unit action


def test_train_vae_checkpoints_resumes_and_writes_its_card(tmp_path):
    from perception_vae.data import collect
    from perception_vae.train import VAETrainConfig, train_vae
    collect(tmp_path / "d", "kuka", episodes=4, steps=3, seed=0, shard_size=6, image_size=32, progress=False)
    small = {"channels": (8, 16), "latent_dim": 8}
    card = train_vae([tmp_path / "d"], tmp_path / "run", VAETrainConfig(kind="action", steps=6, action_steps=4,
                     batch_size=2, checkpoint_every=3, **small), progress=False, command="test")
    assert card["finished"] and card["steps"] == 6 and card["action_steps"] == 4 and card["heldout_episodes"] == 1
    assert (tmp_path / "run" / "checkpoints" / "step_3.pt").exists() and list((tmp_path / "run" / "tb").iterdir())
    card2 = train_vae([tmp_path / "d"], tmp_path / "run", VAETrainConfig(steps=9, batch_size=2, checkpoint_every=3),
                      resume=True, progress=False, command="test resume")
    assert card2["steps"] == 9 and card2["action_steps"] == 4  # the action VAE is not retrained
    model, g, extra = load_checkpoint(tmp_path / "run" / "model.pt", kind="action", in_channels=6)
    assert extra["step"] == 9 and g is not None and np.isfinite(card2["heldout_mse_per_pixel"])


def test_latent_structure_metrics_know_a_perfect_and_a_random_latent():
    from perception_vae.metrics import action_alignment, all_metrics
    rng = np.random.default_rng(0)
    s = rng.uniform(-1, 1, (400, 3))
    perfect = all_metrics(s @ np.diag([2.0, 2.0, 2.0]), s)  # a scaled copy of the state
    assert perfect["triplet_order"] == 1.0 and perfect["spearman"] == pytest.approx(1.0)
    assert perfect["triangle_violation_rate"] == 0.0 and perfect["triangle_triplets"] > 50
    noise = all_metrics(rng.normal(size=(400, 8)), s)
    assert 0.4 < noise["triplet_order"] < 0.6 and abs(noise["spearman"]) < 0.1
    assert noise["triangle_violation_rate"] > 0.5
    a = rng.normal(size=(300, 4))
    assert action_alignment(3.0 * a, a) == pytest.approx(0.0, abs=1e-12)  # same directions, other scale
    assert action_alignment(rng.normal(size=(300, 6)), a) > 0.3


def test_eval_vae_writes_metrics_and_both_figures(tmp_path):
    import json

    from perception_vae.evaluate import main
    c = VAEConfig(**{**TINY, "in_channels": 3, "action_dim": 2})  # a Reacher model: one camera
    for kind in ("vanilla", "action"):
        save_checkpoint(tmp_path / f"{kind}.pt", StateVAE(VAEConfig(**{**c.as_dict(), "kind": kind})).eval(),
                        ActionVAE(c).eval() if kind == "action" else None)
    assert main([str(tmp_path / "vanilla.pt"), str(tmp_path / "action.pt"), "--out", str(tmp_path / "ev"),
                 "--episodes", "2", "--steps", "4"]) == 0
    rows = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert [r["kind"] for r in rows] == ["vanilla", "action"] and all(r["world"] == "reacher" for r in rows)
    for r in rows:
        assert 0 <= r["triplet_order"] <= 1 and -1 <= r["spearman"] <= 1 and r["recon_mse_per_pixel"] > 0
    for png in ("reconstructions.png", "tsne.png"):
        assert (tmp_path / "ev" / png).read_bytes()[:4] == b"\x89PNG"


def test_calibrated_action_embedding_has_unit_mean_norm_and_survives_a_checkpoint(tmp_path):
    torch.manual_seed(0)
    config = VAEConfig(kind="action", **TINY)
    g = ActionVAE(config)
    a = torch.randn(64, 4)
    raw = g.encode(a)[0].norm(dim=1).mean().item()
    scale = g.calibrate(a)
    assert scale == pytest.approx(1.0 / raw, rel=1e-5)
    assert g.embed(a).norm(dim=1).mean().item() == pytest.approx(1.0, rel=1e-5)
    save_checkpoint(tmp_path / "m.pt", StateVAE(config), g)
    _, g2, _ = load_checkpoint(tmp_path / "m.pt")
    assert torch.allclose(g2.embed(a), g.embed(a))


def test_export_drops_the_optimiser_and_keeps_the_model_id(tmp_path):
    from perception_vae.export import main as export
    from perception_vae.model import digest
    torch.manual_seed(0)
    config = VAEConfig(kind="action", **TINY)
    model, g = StateVAE(config), ActionVAE(config)
    opt = torch.optim.Adam(model.parameters())
    model(torch.randint(0, 256, (2, 32, 32, 6), dtype=torch.uint8))[0].sum().backward()
    opt.step()
    save_checkpoint(tmp_path / "full.pt", model, g, {"optimizer": opt.state_dict(), "step": 7})
    assert export([str(tmp_path / "full.pt"), str(tmp_path / "small.pt")]) == 0
    assert (tmp_path / "small.pt").stat().st_size < (tmp_path / "full.pt").stat().st_size
    assert digest(tmp_path / "small.pt") == digest(tmp_path / "full.pt")
    m2, g2, extra = load_checkpoint(tmp_path / "small.pt")
    assert "optimizer" not in extra and extra["step"] == 7
    x = torch.randint(0, 256, (2, 32, 32, 6), dtype=torch.uint8)
    assert torch.equal(m2.encode(x)[0], model.eval().encode(x)[0])
    save_checkpoint(tmp_path / "other.pt", StateVAE(config), g)
    assert digest(tmp_path / "other.pt") != digest(tmp_path / "full.pt")  # other weights, other id
    assert export([str(tmp_path / "full.pt"), str(tmp_path / "small.pt")]) == 2  # never overwrites


def test_export_refuses_metrics_it_cannot_put_in_the_card(tmp_path, capsys):
    """--metrics that is missing, not eval-vae's, or without this checkpoint's row: an error and no export (a
    card silently without its metrics would read as a model never evaluated)."""
    import json

    from perception_vae.export import main as export
    torch.manual_seed(0)
    config = VAEConfig(kind="action", **TINY)
    save_checkpoint(tmp_path / "m.pt", StateVAE(config), ActionVAE(config))
    (tmp_path / "junk.json").write_text("{not json")
    (tmp_path / "other.json").write_text(json.dumps([{"checkpoint": str(tmp_path / "x.pt"), "spearman": 0.5}]))
    for metrics, says in (("none.json", "cannot read --metrics"), ("junk.json", "is not an eval-vae metrics.json"),
                          ("other.json", "has no row for")):
        out = tmp_path / f"out-{metrics}" / "model.pt"
        assert export([str(tmp_path / "m.pt"), str(out), "--metrics", str(tmp_path / metrics)]) == 2
        assert says in capsys.readouterr().err and not out.parent.exists()
    row = {"checkpoint": str(tmp_path / "m.pt"), "observations": 4, "triplet_order": 0.6, "triangle_violation_rate": 0.7,
           "spearman": 0.2, "action_alignment": 0.4}
    (tmp_path / "metrics.json").write_text(json.dumps([row]))
    assert export([str(tmp_path / "m.pt"), str(tmp_path / "ok" / "model.pt"), "--metrics",
                   str(tmp_path / "metrics.json")]) == 0
    assert json.loads((tmp_path / "ok" / "card.json").read_text())["eval_vae"] == row


def _triples_file(path, n, episode0=0, size=8):
    rng = np.random.default_rng(n + episode0)
    obs = rng.integers(0, 256, (n, size, size, 6), dtype=np.uint8)
    np.savez(path, obs=obs, actions=np.arange(n * 4, dtype=np.float32).reshape(n, 4) + 1000 * episode0,
             next_obs=obs[::-1].copy(), episode=np.arange(episode0, episode0 + n), step=np.ones(n, np.int64))
    return path


def test_shards_smaller_than_a_batch_still_train_and_every_triple_keeps_its_own_action(tmp_path):
    from perception_vae.data import TripleShards
    files = [_triples_file(tmp_path / f"s{k}.npz", 3, episode0=10 * k) for k in range(4)]  # 12 triples, 3 per shard
    batches = list(TripleShards(files, batch_size=5, seed=0))
    assert [len(o) for o, _, _ in batches] == [5, 5]  # carried across shards; only the last 2 are dropped
    by_action = {}
    for f in files:
        with np.load(f) as z:
            by_action.update({tuple(a): (o, nx) for a, o, nx in zip(z["actions"], z["obs"], z["next_obs"])})
    for obs, acts, nxt in batches:  # obs, action and next_obs of a triple stay together through the shuffles
        for o, a, nx in zip(obs, acts, nxt):
            assert np.array_equal(by_action[tuple(a)][0], o) and np.array_equal(by_action[tuple(a)][1], nx)
    assert len(TripleShards(files, batch_size=5).head(7)["obs"]) == 7  # bounded: the held-out error reads 7, not 12


@pytest.mark.timeout(60)
def test_train_vae_refuses_bad_numbers_a_split_smaller_than_a_batch_and_a_file_that_is_not_triples(tmp_path, capsys):
    from perception_vae.train import VAETrainConfig, main, train_vae
    _triples_file(tmp_path / "small.npz", 3, size=64)  # 64x64: the default model's smallest image
    with pytest.raises(ValueError, match="fewer than one batch"):  # it used to wait forever for a first batch
        train_vae([tmp_path / "small.npz"], tmp_path / "run", VAETrainConfig(kind="vanilla", steps=2, batch_size=32,
                                                                           heldout=0.0), progress=False)
    (tmp_path / "junk.npz").write_bytes(b"\x00\xffgarbage")
    for args, says in ([str(tmp_path / "small.npz"), "--steps", "-5"], "steps: Input should be greater than or equal to 1"), \
                      ([str(tmp_path / "small.npz"), "--lr", "nan"], "lr: Input should be a finite number"), \
                      ([str(tmp_path / "small.npz"), "--heldout", "1"], "heldout: Input should be less than 1"), \
                      ([str(tmp_path / "junk.npz")], "is not a triples npz file"):
        assert main(args + ["--out", str(tmp_path / "out"), "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert says in err and "unsafely" not in err and "Traceback" not in err


def test_collect_into_a_folder_that_cannot_be_made_is_one_line(tmp_path, capsys):
    from perception_vae.collect import main
    (tmp_path / "file").write_text("")
    assert main([str(tmp_path / "file" / "data"), "--episodes", "1", "--steps", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: cannot write {tmp_path / 'file' / 'data'}") and "Traceback" not in err


def test_an_interrupted_collect_keeps_its_triples_as_a_dataset_that_trains(tmp_path):
    import json
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    from perception_vae.data import TripleShards, dataset_files
    out = tmp_path / "data"
    kuka_cell = str(Path(sys.executable).parent / "kuka-cell")
    proc = subprocess.Popen([kuka_cell, "collect", str(out), "--episodes", "1000", "--steps", "5", "--shard-size", "4",
                             "--image-size", "32", "--no-progress"], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (out / "shard_00001.npz").exists():  # two shards written: mid-run
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err and "it trains as it is" in err
    index = json.loads((out / "index.json").read_text())
    assert index["interrupted"] and index["episodes_finished"] < 1000
    assert index["triples"] == sum(s["triples"] for s in index["shards"]) >= 8
    files = dataset_files(out)
    assert all(f.exists() for f in files) and not list(out.glob("*.partial.npz"))
    assert len(list(TripleShards(files, batch_size=4))) == index["triples"] // 4


@pytest.mark.parametrize("world,channels", [("kuka", 6), ("reacher", 3)])
def test_the_collect_command_writes_a_dataset_for_each_world(tmp_path, world, channels):
    """``kuka-cell collect --world reacher`` (a command of the README's Chapter 4) once refused to start: its
    --image-size check built a Kuka-task cell for the Reacher ("task for world 'reacher' must be one of ('reach',),
    got 'pick'")."""
    from perception_vae import collect as collect_cli
    from perception_vae.data import TripleShards, dataset_files
    out = tmp_path / world
    assert collect_cli.main([str(out), "--world", world, "--episodes", "2", "--steps", "3", "--image-size", "32",
                             "--no-progress"]) == 0
    (batch,) = TripleShards(dataset_files(out), batch_size=6)
    assert batch[0].shape == (6, 32, 32, channels)


def test_a_signal_during_a_cells_construction_stops_collect_after_the_construction(tmp_path, monkeypatch, capsys):
    """kuka-cell collect builds a cell per episode. A SIGTERM or Ctrl-C that raised at once could land inside
    pybullet_utils' BulletClient.__init__ and leave a half-built client whose __del__ printed a traceback (seen
    once in three fresh-clone runs of the test above). The first signal now only asks collect to stop before its
    next step: the construction it arrived in completes, and the collection ends as an interrupted dataset."""
    import json
    import os
    import signal

    import kuka_sim.envs
    from perception_vae import collect as collect_cli
    built, original = [], kuka_sim.envs.CellEnv.__init__

    def init(self, *a, **k):
        if len(built) == 2:  # the third episode's cell: the signal arrives in the middle of its construction
            os.kill(os.getpid(), signal.SIGTERM)
        original(self, *a, **k)
        built.append(True)
    monkeypatch.setattr(kuka_sim.envs.CellEnv, "__init__", init)
    out = tmp_path / "data"
    handlers = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    rc = collect_cli.main([str(out), "--episodes", "10", "--steps", "2", "--shard-size", "4", "--image-size", "32",
                           "--no-progress"], prog="kuka-cell collect")
    err = capsys.readouterr().err
    assert rc == 130 and "it trains as it is" in err, err
    assert len(built) == 3  # the cell the signal arrived in was built whole, and no further one
    index = json.loads((out / "index.json").read_text())
    assert index["interrupted"] and index["episodes_finished"] == 2 and index["triples"] == 4
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == handlers  # restored


def test_collected_shards_are_compressed_and_their_size_is_known(tmp_path, capsys):
    """A 1000-episode Kuka collection wrote 3.8 GB of uncompressed shards, and nothing said so."""
    import json
    import zipfile

    from perception_vae import collect as collect_cli
    assert collect_cli.main([str(tmp_path / "d"), "--world", "kuka", "--episodes", "2", "--steps", "3",
                             "--image-size", "32", "--no-progress"]) == 0
    index = json.loads((tmp_path / "d" / "index.json").read_text())
    shard = tmp_path / "d" / index["shards"][0]["file"]
    with zipfile.ZipFile(shard) as z:
        assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_DEFLATED}
    assert index["shards"][0]["bytes"] == shard.stat().st_size
    assert "MB an episode" in capsys.readouterr().out
