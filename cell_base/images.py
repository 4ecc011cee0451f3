"""Image helpers shared by the simulator, the perception core and the dataset tools (numpy only)."""
from __future__ import annotations

import numpy as np


def stack_channels(images) -> np.ndarray:
    """Images (H, W, C) stacked along the colour axis: ``np.concatenate(images, axis=2)``, a new array, faster.

    numpy copies a last-axis concatenation of 3-channel uint8 images byte by byte in short strided runs; viewed
    as one C-byte item per pixel (a void dtype) each pixel is copied whole. Two 128x128 RGB images: 59 against
    127 us on a 2-vCPU machine (``bench/stack_speed.py``). The in-process latent environments stack each
    observation with it (``perception_vae.core``). Other dtypes or unequal shapes: ``np.concatenate``."""
    images = [np.ascontiguousarray(x) for x in images]
    first = images[0] if images else None
    if first is None or first.ndim != 3 or any(x.dtype != np.uint8 or x.shape != first.shape for x in images):
        return np.concatenate(images, axis=2)
    c = first.shape[2]
    return np.concatenate([x.view(f"V{c}") for x in images], axis=2).view(np.uint8)
