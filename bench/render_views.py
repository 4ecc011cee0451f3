"""Both Kuka camera views with the arm's original visual meshes and with decimated ones, as one PNG, and the
render time of the two cameras for each (medians, alternating rounds in one run); then the same with the
table drawn from its backdrop (kuka_sim.cameras.Backdrop) instead of rasterised on every frame.

Each row of the PNG is one mesh set (``full``, then each ``--ratios`` value of kuka_sim.lowpoly), both
cameras side by side, after the same seed and shifts; the arm's link triangles are printed per row. The
backdrop rows are not drawn: their bytes are checked equal to the row with the same meshes.

    .venv/bin/python bench/render_views.py [--ratios 0.1 0.05 0.03] [--rounds 5] [--renders 40]
        [--png docs/results/views_full_vs_lowpoly.png]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHIFTS = [(0.02, 0.01, -0.03, 0.1)] * 5


def cell_for(ratio, backdrop=False):
    """A pick cell (tower 3, seed 1, five shifts) whose arm has ``ratio`` of its triangles (None: the originals;
    "reacher": a Reacher cell), its static bodies drawn from the backdrop or rasterised on every frame."""
    import kuka_sim.lowpoly as lowpoly
    from kuka_sim.config import CellConfig
    from kuka_sim.worlds import make_cell
    if ratio == "reacher":
        cell = make_cell(CellConfig(world="reacher", task="reach", layout="free", observation_space="images",
                                    max_steps=10**6))
        cell.static_backdrop = backdrop  # read when the cell loads its bodies
        cell.reset(seed=1)
        for _ in SHIFTS:
            cell.step(np.array([0.1, -0.1]))
        cell.images()  # a backdrop renders its layer at the first frame: not in the timed rounds
        return cell
    default = lowpoly.lowpoly_sdf
    if ratio is not None:  # the cell asks lowpoly_sdf for its meshes at load time: hand it this ratio
        lowpoly.lowpoly_sdf = lambda data_dir, _r=ratio: default(data_dir, _r)
    try:
        cell = make_cell(CellConfig(task="pick", max_steps=10**6, render_mesh="full" if ratio is None else "lowpoly"))
        cell.static_backdrop = backdrop  # read when the cell loads its table
        cell.reset(seed=1)
    finally:
        lowpoly.lowpoly_sdf = default
    for a in SHIFTS:
        cell.step(np.array(a))
    cell.images()  # a backdrop renders its layer at the first frame: not in the timed rounds
    return cell


def triangles(ratio) -> int:
    import pybullet_data

    from kuka_sim.lowpoly import SDF, lowpoly_sdf, read_obj
    if ratio is None:
        meshes = sorted((Path(pybullet_data.getDataPath()) / SDF).parent.glob("meshes/link_*.obj"))
    else:
        meshes = sorted(lowpoly_sdf(pybullet_data.getDataPath(), ratio).parent.glob("link_*.obj"))
    return sum(len(read_obj(p)[1]) for p in meshes)


def main() -> int:
    from kuka_sim.lowpoly import RATIO
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--ratios", type=float, nargs="+", default=[0.1, RATIO, 0.03])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--renders", type=int, default=40, help="renders of both cameras per round and mesh set")
    p.add_argument("--png", default=str(ROOT / "docs" / "results" / "views_full_vs_lowpoly.png"))
    o = p.parse_args()
    from PIL import Image

    sets = [None] + o.ratios
    variants = [(r, False) for r in sets] + [(None, True), (RATIO, True), ("reacher", False), ("reacher", True)]
    cells = {v: cell_for(*v) for v in variants}
    times = {v: [] for v in variants}
    for rnd in range(o.rounds):
        for v in (variants if rnd % 2 == 0 else variants[::-1]):
            cell = cells[v]
            t0 = time.perf_counter()
            for _ in range(o.renders):
                for cam in cell.cameras:  # Cell.images() renders once per step: call the cell's renderer itself
                    cell.render_camera(cam)
            times[v].append((time.perf_counter() - t0) / o.renders * 1e3)
    full = float(np.median(times[(None, False)]))
    print(f"{o.rounds} rounds of {o.renders} renders of both 128x128 cameras (pick, tower 3, seed 1; "
          "Reacher: its one camera, seed 1)")
    print("| arm meshes | static bodies | link triangles | ms for both cameras (median) | rounds | full / this |\n"
          "|---|---|---|---|---|---|")
    for v in variants:
        r, backdrop = v
        ms = float(np.median(times[v]))
        per_round = " ".join(f"{t:.2f}" for t in times[v])
        if r == "reacher":
            base = float(np.median(times[("reacher", False)]))
            print(f"| Reacher | {'backdrop (default)' if backdrop else 'rasterised'} | - | {ms:.2f} | {per_round} | "
                  f"{base / ms:.2f} (against the Reacher rasterised) |")
            continue
        label = "full (pybullet_data)" if r is None else f"lowpoly {r:g}" + (" (default)" if r == RATIO else "")
        table = "backdrop" + (" (default)" if r == RATIO else "") if backdrop else "rasterised"
        print(f"| {label} | {table} | {triangles(r)} | {ms:.2f} | {per_round} | {full / ms:.2f} |")
    for r in (None, RATIO, "reacher"):
        same = all(np.array_equal(cells[(r, True)].render_camera(cam), cells[(r, False)].render_camera(cam))
                   for cam in cells[(r, True)].cameras)
        label = "full" if r is None else "Reacher" if r == "reacher" else f"lowpoly {r:g}"
        print(f"{label}: the backdrop's images are " + ("the same bytes as" if same else "NOT the same bytes as")
              + " the rasterised ones")
    rows = [np.concatenate([cells[(r, False)].images()[cam] for cam in ("camera_xz", "camera_yz")], axis=1)
            for r in sets]
    Path(o.png).parent.mkdir(parents=True, exist_ok=True)
    grid = np.concatenate(rows, axis=0)
    Image.fromarray(grid).resize((grid.shape[1] * 2, grid.shape[0] * 2), Image.NEAREST).save(o.png)
    print(f"wrote {o.png}: rows {', '.join('full' if r is None else f'lowpoly {r:g}' for r in sets)}; "
          "columns camera_xz, camera_yz")
    for cell in cells.values():
        cell.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
