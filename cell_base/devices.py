"""A torch device asked for by name, checked before a model is loaded onto it."""
from __future__ import annotations


def device_problem(device: str) -> str | None:
    """Why ``device`` cannot run a model here, or None. Asked-for CUDA on a machine whose torch sees no GPU
    is refused by name: torch's own error names the checkpoint instead, and SB3 falls back to the CPU
    without a word."""
    import torch

    if device.startswith("cuda") and not torch.cuda.is_available():
        return f"device {device!r}: torch sees no CUDA device on this machine; use device cpu (or auto)"
    return None
