"""VAE training speed and held-out error: the default architecture against the plain one, in one run.

Collects Kuka observations (two 128x128 cameras, random shifts, varying tower heights),
holds out a fifth, then trains each architecture (vanilla ELBO, Adam 1e-3, batch 32) for
the same wall-clock budget and reports training images/s, held-out reconstruction error
(mean squared error per pixel in [0, 1]) and single-observation encode latency (median of
200, CPU). The plain architecture: 4 stride-2 convolutions of 32..256 channels, dense to 256.

    .venv/bin/python bench/vae_speed.py [--budget 120] [--observations 800] [--threads 2]
"""
from __future__ import annotations

import argparse
import statistics
import time


def collect(n: int, seed: int = 0):
    import numpy as np

    from kuka_sim.envs import CellEnv
    rng = np.random.default_rng(seed)
    out = []
    env = None
    while len(out) < n:
        if env is not None:
            env.close()
        env = CellEnv(task="pick", tower_height=int(rng.integers(1, 6)), observation_space="images", max_steps=20)
        obs, _ = env.reset(seed=int(rng.integers(0, 2**31)))
        out.append(obs)
        for _ in range(19):
            obs, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
            out.append(obs)
            if term or trunc:
                break
    env.close()
    return np.stack(out[:n])


def run(channels, data, held, budget: float, batch: int = 32):
    import numpy as np
    import torch

    from perception_vae.model import StateVAE, VAEConfig, parameter_count, vanilla_loss
    torch.manual_seed(0)
    model = StateVAE(VAEConfig(kind="vanilla", channels=tuple(channels)))
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    x = torch.from_numpy(data)
    rng = np.random.default_rng(0)
    seen, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < budget:
        idx = torch.from_numpy(rng.integers(0, len(x), batch))
        opt.zero_grad()
        vanilla_loss(model, x[idx])["loss"].backward()
        opt.step()
        seen += batch
    rate = seen / (time.perf_counter() - t0)
    model.eval()
    with torch.no_grad():
        h = torch.from_numpy(held)
        err = []
        for i in range(0, len(h), 64):
            part = h[i:i + 64]
            err.append(((model.decode(model.encode(part)[0]) - StateVAE.to_input(part)) ** 2).mean().item() * len(part))
        mse = sum(err) / len(h)
        one = h[:1]
        lat = []
        for _ in range(200):
            t = time.perf_counter()
            model.encode(one)
            lat.append((time.perf_counter() - t) * 1000)
    return {"params": parameter_count(model), "images_per_s": rate, "heldout_mse": mse,
            "encode_ms": statistics.median(lat), "images_seen": seen}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--budget", type=float, default=120.0, help="training seconds per architecture")
    p.add_argument("--observations", type=int, default=800)
    p.add_argument("--threads", type=int, default=2, help="torch threads")
    opts = p.parse_args()
    import numpy as np
    import torch

    torch.set_num_threads(opts.threads)
    t = time.perf_counter()
    data = collect(opts.observations)
    rng = np.random.default_rng(1)
    order = rng.permutation(len(data))
    cut = len(data) // 5
    held, train = data[order[:cut]], data[order[cut:]]
    print(f"collected {len(data)} observations {data.shape[1:]} in {time.perf_counter() - t:.0f} s; "
          f"{len(train)} train, {len(held)} held out; {opts.budget:.0f} s of training each, {opts.threads} threads")
    results = {}
    for name, ch in (("plain (4 convs 32..256)", (32, 64, 128, 256)), ("default (5 convs 8..128)", (8, 16, 32, 64, 128))):
        results[name] = run(ch, train, held, opts.budget)
        r = results[name]
        print(f"{name}: {r['params'] / 1e6:.1f}M parameters, {r['images_per_s']:.1f} images/s, held-out MSE "
              f"{r['heldout_mse']:.5f} after {r['images_seen']} images, encode {r['encode_ms']:.2f} ms (median of 200)",
              flush=True)
    a, b = results["plain (4 convs 32..256)"], results["default (5 convs 8..128)"]
    print(f"default / plain: {b['images_per_s'] / a['images_per_s']:.1f}x images/s, held-out MSE "
          f"{b['heldout_mse'] / a['heldout_mse']:.2f}x, encode {b['encode_ms']:.2f} ms vs {a['encode_ms']:.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
