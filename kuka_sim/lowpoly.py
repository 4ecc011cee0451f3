"""Low-polygon *visual* meshes for the Kuka arm: the cameras render fewer triangles, physics is unchanged.

The arm's eight link meshes in pybullet_data have 14,758 triangles; rendering them is
most of the two cameras' cost (the table and blocks are a few dozen). This module
decimates each visual mesh with fast-simplification (quadric error metric) to
``ratio`` of its triangles, writes it as OBJ with area-weighted vertex normals, and
writes a copy of ``kuka_with_gripper2.sdf`` whose visual URIs point at them. Collision
geometry, inertias and joints are the original file's, so the simulation is identical
(tested: same seed and shifts give bit-identical features); only the rendered surface
is coarser. Files go to a cache folder (``KUKA_CELL_CACHE``, default
``~/.cache/kuka_cell``) keyed by a digest of the inputs, written atomically, so parallel
workers share them.
"""
from __future__ import annotations

import hashlib
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np

from cell_base.paths import cache_root

VERSION = 1
SDF = "kuka_iiwa/kuka_with_gripper2.sdf"
RATIO = 0.05
"""The fraction of each link mesh's triangles kept: 740 of 14,758. At 0.05 the pictures still show every link's
shape and colours (``bench/render_views.py`` writes both views beside the originals); at 0.03 gaps open between
links. At 0.1 both cameras took 4.10 ms, against 3.72 ms at 0.05 and 9.63 ms with the originals
(``bench/render_views.py``)."""


def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) and triangles (m, 3) of an OBJ file (polygons fanned into triangles)."""
    verts, faces = [], []
    for line in path.read_text().splitlines():
        if line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
            idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
            faces.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
    return np.asarray(verts, dtype=np.float64), np.asarray(faces, dtype=np.int64)


def vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    tri = verts[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 * area: area-weighted
    out = np.zeros_like(verts)
    for k in range(3):
        np.add.at(out, faces[:, k], n)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, norm, out=np.tile([0.0, 0.0, 1.0], (len(out), 1)), where=norm > 0)


def write_obj(path: Path, verts: np.ndarray, faces: np.ndarray, mtl: str | None = None) -> None:
    normals = vertex_normals(verts, faces)
    lines = [f"# decimated by kuka_sim.lowpoly v{VERSION}"]
    if mtl:
        lines += [f"mtllib {mtl}", "usemtl None"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in verts]
    lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in normals]
    lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in faces + 1]
    path.write_text("\n".join(lines) + "\n")


def decimate(verts: np.ndarray, faces: np.ndarray, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    import fast_simplification

    points, tris = fast_simplification.simplify(verts, faces.astype(np.int32), target_reduction=1.0 - ratio)
    return np.asarray(points, dtype=np.float64), np.asarray(tris, dtype=np.int64)


def lowpoly_sdf(data_dir: str | Path, ratio: float = RATIO) -> Path:
    """Path of the Kuka SDF with decimated visual meshes (built once per inputs and ratio)."""
    if not 0.0 < ratio <= 1.0:
        raise ValueError(f"ratio must be in (0, 1], got {ratio}")
    data_dir = Path(data_dir)
    sdf_path = data_dir / SDF
    text = sdf_path.read_text()
    visuals = sorted(set(re.findall(r"<uri>(meshes/link_\d\.obj)</uri>", text)))
    h = hashlib.sha256(f"{VERSION} {ratio}".encode() + text.encode())
    for rel in visuals:
        h.update((sdf_path.parent / rel).read_bytes())
    out_dir = cache_root() / f"lowpoly-{h.hexdigest()[:16]}"
    target = out_dir / "kuka_with_gripper2_lowpoly.sdf"
    if target.exists():
        return target
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".lowpoly-", dir=out_dir.parent))
    for rel in visuals:
        src = sdf_path.parent / rel
        verts, faces = read_obj(src)
        v2, f2 = decimate(verts, faces, ratio)
        mtl = src.with_suffix(".mtl")
        if mtl.exists():
            (tmp / mtl.name).write_bytes(mtl.read_bytes())
        write_obj(tmp / src.name, v2, f2, mtl.name if mtl.exists() else None)
    base = sdf_path.parent

    def uri(match: re.Match) -> str:
        rel = match.group(1).lstrip("/")
        if rel in visuals:
            return f"<uri>{out_dir / Path(rel).name}</uri>"
        return f"<uri>{base / rel}</uri>"  # collision meshes and the gripper's: the originals, by absolute path

    (tmp / target.name).write_text(re.sub(r"<uri>([^<]+)</uri>", uri, text))
    try:
        tmp.rename(out_dir)
    except OSError:  # another process built it first: use theirs
        shutil.rmtree(tmp, ignore_errors=True)
    return target
