"""In-process encode time of the VAE encoder: stacked observations by batch size, and the node's path.

``Encoder.encode_batch`` of N stacked observations (what the in-process latent environments and
evaluations run), for each N of ``--batches``; and, for a two-camera model, what ``perception_node``
runs per observation: the first camera's part (off the lockstep path: it runs while ``sim_node``
renders the second camera) and then the second camera's part with ``combine`` (on the path). Medians
of ``--repeats`` calls, hot, one thread, random images (the encoder's work does not depend on them).
An older revision without the split (no ``Encoder.part``) reports the batches only.

    .venv/bin/python bench/encode_speed.py [--checkpoint M.pt] [--engine auto] [--batches 1 4 16] [--repeats 200]
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from perception_vae.bundled_models import BUNDLED_VAE

ROOT = Path(__file__).resolve().parents[1]
def median_ms(f, repeats: int) -> float:
    f()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", default=str(BUNDLED_VAE["kuka"]))
    p.add_argument("--engine", default="auto")
    p.add_argument("--batches", type=int, nargs="+", default=[1, 4, 16])
    p.add_argument("--repeats", type=int, default=200)
    o = p.parse_args()
    import numpy as np
    import torch

    from perception_vae.core import Encoder
    torch.set_num_threads(1)
    enc = Encoder(o.checkpoint, engine=o.engine)
    c = enc.config
    rng = np.random.default_rng(0)
    print(f"{o.checkpoint}: {c.image_size}x{c.image_size}x{c.in_channels}, engine {enc.engine}, "
          f"medians of {o.repeats}, hot, 1 thread")
    for n in o.batches:
        obs = rng.integers(0, 256, (n, c.image_size, c.image_size, c.in_channels), dtype=np.uint8)
        ms = median_ms(lambda obs=obs: enc.encode_batch(obs), max(5, o.repeats // n))
        print(f"encode_batch of {n:3d}: {ms:7.3f} ms ({ms / n:.3f} ms per observation)")
    if hasattr(enc, "part") and getattr(enc, "cameras", 1) > 1:
        k = c.in_channels // enc.cameras
        images = [np.ascontiguousarray(rng.integers(0, 256, (c.image_size, c.image_size, k), dtype=np.uint8))
                  for _ in range(enc.cameras)]
        first = enc.part(0, images[0])
        off = median_ms(lambda: enc.part(0, images[0]), o.repeats)
        rest = [first] + [None] * (enc.cameras - 1)

        def on_path():
            for i in range(1, enc.cameras):
                rest[i] = enc.part(i, images[i])
            return enc.combine(rest)

        on = median_ms(on_path, o.repeats)
        print(f"perception_node per observation: first camera's part {off:.3f} ms (off the lockstep path), "
              f"then the last part and combine {on:.3f} ms (on it)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
