"""Training curves from a run's TensorBoard logs (read with tensorboard's own reader) as PNG."""
from __future__ import annotations

import sys
from pathlib import Path


def scalars(run: Path, tag: str) -> tuple[list[int], list[float]]:
    """(steps, values) of one scalar tag over every event file of the run, in step order."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    points = {}
    for events in sorted(Path(run, "tb").glob("**/events.out.tfevents.*")):
        acc = EventAccumulator(str(events), size_guidance={"scalars": 0})
        acc.Reload()
        if tag in acc.Tags().get("scalars", []):
            for e in acc.Scalars(tag):
                points[e.step] = e.value
    steps = sorted(points)
    return steps, [points[s] for s in steps]


def plot_curves(runs: list[Path], out: Path, tags=("episode/success_rate", "rollout/ep_rew_mean")) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if missing := [str(run) for run in runs if not (Path(run) / "tb").is_dir()]:
        print(f"curves: no TensorBoard logs (tb/) in {', '.join(missing)}: not plotted", file=sys.stderr)
    fig, axes = plt.subplots(1, len(tags), figsize=(5 * len(tags), 3.5), squeeze=False)
    for ax, tag in zip(axes[0], tags):
        for run in runs:
            steps, values = scalars(run, tag)
            if steps:
                ax.plot(steps, values, label=Path(run).name)
        ax.set_title(tag)
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
        if not ax.lines:  # e.g. a run too short for one logged episode: say so instead of an empty frame
            ax.text(0.5, 0.5, f"no {tag} scalars yet", ha="center", va="center", transform=ax.transAxes)
    drawn = [ax for ax in axes[0] if ax.lines]
    if drawn:
        drawn[0].legend(fontsize=7)
    return save_figure(fig, out)


def save_figure(fig, out: Path) -> Path:
    """Write a matplotlib figure as PNG (its folder made), close it, and return ``out``."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
